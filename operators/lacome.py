"""Lacome variable-h weak gradient: D_w(g)_i = sum_j w_j (g_i xi^s_ij - g_j xi^s_ji) (docs/theory.md §2.5).

The weak formulation with variable smoothing length: the negative adjoint of `lacome_strong`, i.e.
the scatter projection of the gradient, with the dW/dh grad h terms of both particles. The pair term
w_i w_j (g_i xi^s_ij - g_j xi^s_ji) is antisymmetric whatever h_i, h_j, grad h_i, grad h_j, so the
operator is conservative for any smoothing-length field; it is not exact for constants (residual
sum_j w_j (xi^s_ij - xi^s_ji)). Reduces to `conservative` for constant h."""

from typing import Any

import warp as wp

from warp_sph.plugin import OperatorSpec


@wp.func
def pair(fi: Any, fj: Any, p: Any):
    return fi * p.g_ij - fj * p.g_ji


@wp.func
def flux_pair(p: Any):
    # (xi^s_ij - xi^s_ji)/2: the antisymmetric part of the weak kernel, for flux-form schemes
    return type(p.r)(0.5) * (p.g_ij - p.g_ji)


OPERATOR = OperatorSpec(
    name="lacome",
    pair=pair,
    summary="Lacome variable-h weak gradient, conservative for any h and grad h",
    formula="sum_j w_j (f_i xi^s_ij - f_j xi^s_ji)",
    exact_constant=False,
    exact_linear=False,
    conservative=True,
    adjoint="lacome_strong",
    flux_pair=flux_pair,
    needs_grad_h=True,
    pair_gradient="own_h",
    reference="Lacome (SPHINX); docs/theory.md §2.5 (re-derived)",
)
