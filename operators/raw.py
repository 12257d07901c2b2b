"""Raw SPH gradient: D(f)_i = sum_j w_j f_j gradW_ij (docs/theory.md §2.2).

The plain quadrature of the kernel-smoothed gradient. Exact for constants only where the zero-order
moment M0_i = sum_j w_j gradW_ij vanishes (interior of a perfect lattice), so it fails at free
surfaces and on disordered particles. Not conservative. It is its own adjoint: with the symmetric
h_ij, gradW_ji = -gradW_ij, so <D f, g>_h = sum_ij w_i w_j g_i f_j gradW_ij = -<f, D g>_h. Kept as the
baseline every correction is measured against."""

from typing import Any

import warp as wp

from warp_sph.plugin import OperatorSpec


@wp.func
def pair(fi: Any, fj: Any, p: Any):
    return fj * p.g_ij


OPERATOR = OperatorSpec(
    name="raw",
    pair=pair,
    summary="raw SPH gradient sum_j w_j f_j gradW_ij",
    formula="sum_j w_j f_j gradW_ij",
    exact_constant=False,
    exact_linear=False,
    conservative=False,
    adjoint="raw",
    reference="Gingold & Monaghan (1977); Lucy (1977)",
)
