"""Linearly consistent strong gradient: D_ls(f)_i = sum_j w_j (f_j - f_i) A_ij with the corrected A_ij of
`consistent_linear` (docs/theory.md §2.7).

Exact for constants by construction and the exact negative adjoint of `consistent_linear` (A_ij = -A_ji). Its
error on a linear field is the first-moment error sum_j w_j A_ij x_ji^T - I left by the regularised solve. Where
every support is complete the rows vanish, so it equals the weak form up to the solve's residual and is
conservative too; at a free surface it keeps its exactness and loses conservation (the weak form does the
opposite)."""

from typing import Any

import warp as wp

from warp_sph.plugin import OperatorSpec
from warp_sph_operators.consistent_linear import linear_gradient


@wp.func
def pair(fi: Any, fj: Any, p: Any):
    return (fj - fi) * linear_gradient(p)


OPERATOR = OperatorSpec(
    name="consistent_linear_strong",
    pair=pair,
    summary="linearly consistent strong gradient, the exact adjoint of consistent_linear",
    formula="sum_j w_j (f_j - f_i) A_ij, A_ij as in consistent_linear",
    exact_constant=True,
    exact_linear=False,
    conservative=True,
    adjoint="consistent_linear",
    flux_pair=linear_gradient,
    closed_sets_only=("conservative",),
    reference="docs/theory.md §2.7 (constructed here)",
)
