"""Consistent weak Lacome gradient: D_c(f)_i = sum_j w_j (f_i + f_j) A_ij, with (docs/theory.md §2.7)

    A_ij = 1/2 (B_i xi^s_ij - B_j xi^s_ji) + (q_i - q_j) psi_ij,

the antisymmetric part of the renormalised Lacome variable-h kernel (xi^s with its dW/dh grad h terms, B_i its
correction matrix) corrected by per-particle vectors q so that every row sums to zero: sum_j w_j A_ij = 0
(psi_ij = |dW/dr(r_ij, max(h_i, h_j))|, which has the support of the neighbour relation; q is solved for on the
device by conjugate gradients, see warp_sph.rowsum).
A_ij = -A_ji whatever q, so the operator is conservative exactly, and the zero rows make it exact for constants —
the combination no other operator here has. Its exact negative adjoint is `lacome_consistent_strong` (the
difference form with the same A_ij; both are the same operator up to the solve's residual). On sets with a free
surface (truncated supports) the rows of the surface particles are left free: no operator can be conservative and
exact for constants there without boundary terms, so exactness for constants is declared for closed sets only.
It reduces to the renormalised symmetric form 1/2 (B_i + B_j) gradW_ij + (q_i - q_j) psi_ij for constant h."""

from typing import Any

import warp as wp

from warp_sph.plugin import OperatorSpec


@wp.func
def consistent_gradient(p: Any):
    # A_ij: antisymmetric for any q; its rows sum to zero once q is solved for
    return type(p.r)(0.5) * (p.B_i * p.g_ij - p.B_j * p.g_ji) + (p.q_i - p.q_j) * p.psi_ij


@wp.func
def pair(fi: Any, fj: Any, p: Any):
    return (fi + fj) * consistent_gradient(p)


OPERATOR = OperatorSpec(
    name="lacome_consistent",
    pair=pair,
    summary="consistent weak Lacome gradient: conservative and exact for constants (row-sum corrected)",
    formula="sum_j w_j (f_i + f_j) A_ij, A_ij = (B_i xi^s_ij - B_j xi^s_ji)/2 + (q_i - q_j) psi_ij, "
            "sum_j w_j A_ij = 0",
    exact_constant=True,
    exact_linear=False,
    conservative=True,
    adjoint="lacome_consistent_strong",
    flux_pair=consistent_gradient,
    needs_grad_h=True,
    pair_gradient="own_h",
    closed_sets_only=("exact_constant",),
    reference="Lacome (SPHINX); docs/theory.md §2.5, §2.7 (constructed here); cf. Lanson & Vila (2008)",
)
