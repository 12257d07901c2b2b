"""Bonet-Lok renormalised gradient: D(f)_i = sum_j w_j (f_j - f_i) B_i gradW_ij (docs/theory.md §2.2).

B_i = [sum_j w_j gradW_ij (x) (x_j - x_i)]^-1, gradient as the first factor. Exact for linear fields,
also where the support is truncated (free surface, walls). Not conservative; its adjoint is
`renormalised_conservative`. Where the moment matrix is singular or ill-conditioned (isolated
particles, thin layers) B_i falls back to the identity and the fallbacks are counted."""

from typing import Any

import warp as wp

from warp_sph.plugin import OperatorSpec


@wp.func
def pair(fi: Any, fj: Any, p: Any):
    return (fj - fi) * (p.B_i * p.g_ij)


OPERATOR = OperatorSpec(
    name="renormalised",
    pair=pair,
    summary="Bonet-Lok renormalised difference gradient, exact for linear fields",
    formula="sum_j w_j (f_j - f_i) B_i gradW_ij",
    exact_constant=True,
    exact_linear=True,
    conservative=False,
    adjoint="renormalised_conservative",
    reference="Bonet & Lok (1999), CMAME 180:97; Oger et al. (2007), JCP 225:1472",
)
