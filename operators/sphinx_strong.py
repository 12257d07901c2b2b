"""SPHINX strong gradient, first order: D*(f)_i = sum_j w_j (f_j - f_i) A_ij with the A_ij of `sphinx`
(docs/theory.md §2.7, docs/sphinx.md).

The exact negative adjoint of `sphinx` (A_ij = -A_ji). Exact for constants by construction and, where the first
moments are solved (every row with a complete support), exact for linear fields; there the rows vanish too, so it
equals the weak form up to the solve's residual and is conservative. At a free surface it keeps its exactness for
constants and loses conservation (the weak form does the opposite)."""

from typing import Any

import warp as wp

from warp_sph.plugin import OperatorSpec
from warp_sph_operators.sphinx import sphinx_gradient


@wp.func
def pair(fi: Any, fj: Any, p: Any):
    return (fj - fi) * sphinx_gradient(p)


OPERATOR = OperatorSpec(
    name="sphinx_strong",
    pair=pair,
    summary="SPHINX strong gradient, the exact adjoint of sphinx: exact for linear fields where moments are solved",
    formula="sum_j w_j (f_j - f_i) A_ij, A_ij as in sphinx",
    exact_constant=True,
    exact_linear=True,
    conservative=True,
    adjoint="sphinx",
    flux_pair=sphinx_gradient,
    closed_sets_only=("conservative", "exact_linear"),
    moment_solve="exact",
    reference="docs/theory.md §2.7, docs/sphinx.md (constructed here)",
)
