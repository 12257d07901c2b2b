"""Consistent strong Lacome gradient: D_cs(f)_i = sum_j w_j (f_j - f_i) A_ij with the row-sum corrected A_ij of
`lacome_consistent` (docs/theory.md §2.7).

Exact for constants by construction, and the exact negative adjoint of `lacome_consistent` (A_ij = -A_ji). Where
every support is complete the rows of A sum to zero, so this difference form equals the sum form up to the row-sum
solve's residual and is conservative too; at a free surface it keeps its exactness and loses conservation (the
weak form does the opposite). Reduces to the renormalised symmetric difference form for constant h."""

from typing import Any

import warp as wp

from warp_sph.plugin import OperatorSpec
from warp_sph_operators.lacome_consistent import consistent_gradient


@wp.func
def pair(fi: Any, fj: Any, p: Any):
    return (fj - fi) * consistent_gradient(p)


OPERATOR = OperatorSpec(
    name="lacome_consistent_strong",
    pair=pair,
    summary="consistent strong Lacome gradient, the exact adjoint of lacome_consistent",
    formula="sum_j w_j (f_j - f_i) A_ij, A_ij as in lacome_consistent",
    exact_constant=True,
    exact_linear=False,
    conservative=True,
    adjoint="lacome_consistent",
    flux_pair=consistent_gradient,
    needs_grad_h=True,
    pair_gradient="own_h",
    closed_sets_only=("conservative",),
    reference="Lacome (SPHINX); docs/theory.md §2.5, §2.7 (constructed here)",
)
