"""Lacome variable-h strong gradient: D_s(f)_i = sum_j w_j (f_j - f_i) xi^s_ij (docs/theory.md §2.5).

xi^s_ij = dW/dr(r_ij, h_i) e_ij + dW/dh(r_ij, h_i) grad h_i is the chain-rule gradient of the gather
kernel W(x_i - x_j, h(x_i)): each particle uses its own smoothing length and its grad h. Exact for
constants by construction; exact for linear fields only where sum_j w_j xi^s_ij (x) (x_j - x_i) = I.
Not conservative; its adjoint is `lacome`. grad h is computed with the `renormalised` operator when
the particle set does not carry it. Reduces to `classic` (with h_i in place of h_ij) for constant h."""

from typing import Any

import warp as wp

from warp_sph.plugin import OperatorSpec


@wp.func
def pair(fi: Any, fj: Any, p: Any):
    return (fj - fi) * p.g_ij


OPERATOR = OperatorSpec(
    name="lacome_strong",
    pair=pair,
    summary="variable-h strong (gather, chain rule with grad h) difference gradient",
    formula="sum_j w_j (f_j - f_i) xi^s_ij,  xi^s_ij = dW/dr(r_ij,h_i) e_ij + dW/dh(r_ij,h_i) grad h_i",
    exact_constant=True,
    exact_linear=False,
    conservative=False,
    adjoint="lacome",
    needs_grad_h=True,
    pair_gradient="own_h",
    reference="Lacome (SPHINX); docs/theory.md §2.5 (re-derived)",
)
