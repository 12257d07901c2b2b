"""Adjoint of the renormalised gradient: D(f)_i = sum_j w_j (f_i B_i + f_j B_j) gradW_ij (theory.md §2.2).

The negative adjoint of `renormalised` under <f, g>_h: conservative (the pair term is antisymmetric)
but, like every conservative renormalised form, neither exact for constants nor for linear fields
(theory.md §2.2, item 4). Do not use it as a pressure gradient at a free surface without dealing
with its zero-order residual."""

from typing import Any

import warp as wp

from warp_sph.registry import OperatorSpec


@wp.func
def pair(fi: Any, fj: Any, gi: Any, gj: Any, Bi: Any, Bj: Any):
    return fi * (Bi * gi) + fj * (Bj * gi)


@wp.func
def flux_pair(gi: Any, gj: Any, Bi: Any, Bj: Any):
    # (B_i + B_j)/2 gradW_ij: the antisymmetric renormalised pair gradient a single Riemann flux G_ij multiplies
    # (theory.md §2.2 item 4; it differs from the (f_i B_i + f_j B_j) split only at O(B_i - B_j))
    return (type(gi[0])(0.5) * (Bi + Bj)) * gi


OPERATOR = OperatorSpec(
    name="renormalised_conservative",
    pair=pair,
    summary="conservative adjoint of the renormalised gradient",
    formula="sum_j w_j (f_i B_i + f_j B_j) gradW_ij",
    exact_constant=False,
    exact_linear=False,
    conservative=True,
    adjoint="renormalised",
    flux_pair=flux_pair,
    needs_correction=True,
    reference="Bonet & Lok (1999); Vila (1999), M3AS 9:161",
)
