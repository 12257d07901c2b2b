"""SPHINX weak gradient, first order: D(f)_i = sum_j w_j (f_i + f_j) A_ij, conservative, exact for constants and
for linear fields on every row it solves, with its strong adjoint `sphinx_strong` (docs/theory.md §2.7, docs/sphinx.md).

    A_ij = 1/2 (B_i + B_j) gradW_ij + psi_ij [q_i - q_j + (Q_i + Q_j) x_ji],        x_ji = x_j - x_i,

the antisymmetric renormalised pair gradient (mean h) plus the correction of least norm (sum w_i w_j |dA_ij|^2 /
psi_ij, psi_ij = |dW/dr(r_ij, max(h_i, h_j))|) that makes, on every row i,

    sum_j w_j A_ij = 0   (constants)        and        sum_j w_j A_ij x_ji^T = I   (linear fields).

A_ij = -A_ji for any q, Q, so the operator is conservative exactly (sum_i w_i D(f)_i = 0) and <D f, g> =
-<f, D* g> with D* = sphinx_strong; the least-norm correction is of this form because q and Q are the Lagrange
multipliers of the two constraint sets. Unlike `consistent_linear` (the same A_ij with the moments in regularised
least squares, mu = 1e-2, which leaves 2-4 % of first-moment error that does not fall under refinement) the
constraints are solved without regularisation to the solver's moment tolerance (1e-10 float64, 1e-5 float32) by
device CG (warp_sph.ops.moment_exact). Rows it cannot make exact — truncated supports (a free surface, a boundary
without ghosts): they are left free, exact for nothing, and absorb what the closed rows need; on a bounded set the
targets would contradict each other otherwise — are counted in the report (free_rows), as are solved rows the
solve did not bring under the tolerance (moment_inexact). The cost: the constraint system acts like a fourth-order
operator on smooth corrections, so the CG needs about (L / h)^2 iterations on a set of side L: a set-up solve, warm
starts on moving particles. Not differentiable (the adjoint of the two-stage solve is not written)."""

from typing import Any

import warp as wp

from warp_sph.plugin import OperatorSpec


@wp.func
def sphinx_gradient(p: Any):
    # A_ij: antisymmetric for any q, Q; rows zero and first moments the identity once they are solved for
    return (type(p.r)(0.5) * (p.B_i + p.B_j)) * p.g_ij + p.psi_ij * (p.q_i - p.q_j - (p.Q_i + p.Q_j) * p.x_ij)


@wp.func
def pair(fi: Any, fj: Any, p: Any):
    return (fi + fj) * sphinx_gradient(p)


OPERATOR = OperatorSpec(
    name="sphinx",
    pair=pair,
    summary="SPHINX weak gradient: conservative, exact for constants and linear fields (solved moments)",
    formula="sum_j w_j (f_i + f_j) A_ij, A_ij = (B_i + B_j)/2 gradW_ij + psi_ij [q_i - q_j + (Q_i + Q_j) x_ji], "
            "sum_j w_j A_ij = 0, sum_j w_j A_ij x_ji^T = I (least-norm correction, solved exactly)",
    exact_constant=True,
    exact_linear=True,
    conservative=True,
    adjoint="sphinx_strong",
    flux_pair=sphinx_gradient,
    closed_sets_only=("exact_constant", "exact_linear"),
    moment_solve="exact",
    reference="docs/theory.md §2.7, docs/sphinx.md (constructed here); cf. Trask, Bochev & Perego (2020), "
              "Vila (1999)",
)
