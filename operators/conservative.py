"""Conservative (sum) SPH gradient: D*(f)_i = sum_j w_j (f_i + f_j) gradW_ij (docs/theory.md §2.2).

The negative adjoint of `classic`: the pair term w_i w_j (f_i + f_j) gradW_ij is antisymmetric under
i <-> j, so sum_i w_i D*(f)_i = 0 for every f (momentum conservation when f is a pressure). It carries
the zero-order residual 2 f_i M0_i: not exact for constants on disordered sets or at a truncated
support, where that residual vanishes only if f_i = 0 (why it suits p = 0 at a free surface).
Warning: diverges like 1/h on disordered particles at fixed dx/h (docs/theory.md §2.2 table)."""

from typing import Any

import warp as wp

from warp_sph.plugin import OperatorSpec


@wp.func
def pair(fi: Any, fj: Any, p: Any):
    return (fi + fj) * p.g_ij


@wp.func
def flux_pair(p: Any):
    return p.g_ij  # gradW_ij, antisymmetric with h_ij


OPERATOR = OperatorSpec(
    name="conservative",
    pair=pair,
    summary="sum gradient, the conservative adjoint of classic",
    formula="sum_j w_j (f_i + f_j) gradW_ij",
    exact_constant=False,
    exact_linear=False,
    conservative=True,
    adjoint="classic",
    flux_pair=flux_pair,
    reference="Marrone et al. (2011), CMAME 200:1526 (delta-SPH pressure gradient)",
)
