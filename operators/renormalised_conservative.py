"""Adjoint of the renormalised gradient: D(f)_i = sum_j w_j (f_i B_i + f_j B_j) gradW_ij (docs/theory.md §2.2).

The negative adjoint of `renormalised` under <f, g>_h: conservative (the pair term is antisymmetric)
but, like every conservative renormalised form, neither exact for constants nor for linear fields
(docs/theory.md §2.2, item 4). Do not use it as a pressure gradient at a free surface without dealing
with its zero-order residual."""

from typing import Any

import warp as wp

from warp_sph.plugin import OperatorSpec


@wp.func
def pair(fi: Any, fj: Any, p: Any):
    return fi * (p.B_i * p.g_ij) + fj * (p.B_j * p.g_ij)


@wp.func
def flux_pair(p: Any):
    # (B_i + B_j)/2 gradW_ij: the antisymmetric renormalised pair gradient a single Riemann flux G_ij multiplies
    # (docs/theory.md §2.2 item 4; it differs from the (f_i B_i + f_j B_j) split only at O(B_i - B_j))
    return (type(p.r)(0.5) * (p.B_i + p.B_j)) * p.g_ij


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
    reference="Bonet & Lok (1999); Vila (1999), M3AS 9:161",
)
