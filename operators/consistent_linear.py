"""Linearly consistent weak gradient: D_l(f)_i = sum_j w_j (f_i + f_j) A_ij, with (docs/theory.md §2.7)

    A_ij = 1/2 (B_i + B_j) gradW_ij + psi_ij [q_i - q_j + (Q_i + Q_j) x_ji],        x_ji = x_j - x_i,

the antisymmetric renormalised pair gradient (mean h, B_i its correction matrix) corrected by a per-particle vector
q_i and matrix Q_i so that the rows sum to zero, sum_j w_j A_ij = 0, and the first moments come to the identity,
sum_j w_j A_ij x_ji^T = I (psi_ij = |dW/dr(r_ij, max(h_i, h_j))|). A_ij = -A_ji whatever q and Q, so the
operator is conservative exactly; the zero rows make it exact for constants; with exact first moments it would be
exact for linear fields too. The moments are imposed in regularised least squares (warp_sph.rowsum, stage 1; the
exact system is singular, and on irregular sets with h ~ 1.3 dx slightly infeasible) and the rows exactly on top
(stage 2), so linear exactness is not declared: the first-moment error left is reported by the solve (of the order
of the regularisation mu, default 1e-2, times the uncorrected error where the constraints can be met). What it
removes is the pair gradient's first-moment error, the floor under the shallow-water error on sets whose smoothing
lengths vary per particle (docs/validation.md §1.3). Its exact negative adjoint is `consistent_linear_strong`.
Not differentiable (the regularised two-stage solve has no adjoint here; lacome_consistent's has)."""

from typing import Any

import warp as wp

from warp_sph.plugin import OperatorSpec


@wp.func
def linear_gradient(p: Any):
    # A_ij: antisymmetric for any q, Q; rows zero and first moments the identity once they are solved for
    return (type(p.r)(0.5) * (p.B_i + p.B_j)) * p.g_ij + p.psi_ij * (p.q_i - p.q_j - (p.Q_i + p.Q_j) * p.x_ij)


@wp.func
def pair(fi: Any, fj: Any, p: Any):
    return (fi + fj) * linear_gradient(p)


OPERATOR = OperatorSpec(
    name="consistent_linear",
    pair=pair,
    summary="linearly consistent weak gradient: conservative, exact for constants, first moments corrected",
    formula="sum_j w_j (f_i + f_j) A_ij, A_ij = (B_i + B_j)/2 gradW_ij + psi_ij [q_i - q_j + (Q_i + Q_j) x_ji], "
            "sum_j w_j A_ij = 0, sum_j w_j A_ij x_ji^T = I (regularised)",
    exact_constant=True,
    exact_linear=False,
    conservative=True,
    adjoint="consistent_linear_strong",
    flux_pair=linear_gradient,
    closed_sets_only=("exact_constant",),
    reference="docs/theory.md §2.7 (constructed here); cf. Lanson & Vila (2008), Vila (1999)",
)
