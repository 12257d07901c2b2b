"""Stage 1 of the first-moment correction solved exactly (operators declaring ``moment_solve="exact"``: sphinx).

The unknowns and the system are those of the regularised stage (:mod:`.rowsum`): y = (q, Q) per particle, the pair
gradient A_ij = A0_ij + psi_ij [q_i - q_j + (Q_i + Q_j) x_ji], and on every solved row the d + d^2 constraints

    sum_j w_j A_ij = 0,        sum_j w_j A_ij x_ji^T = I.

K = W G Psi G^T W is the matrix of both constraint sets over y; its solution of K dy = -W R(y) is the correction of
least norm sum w_i w_j |dA_ij|^2 / psi_ij that meets them (the Lagrange multipliers of that problem are y, which
is why A_ij has this form). Here there is no regularisation (mu = 0): Jacobi-preconditioned CG cycles, each from
the true residual of the current y, until every solved row meets both constraint sets to ``moment_tol``
(dimensionless: |row sum| h_i and |moments - I| in the Frobenius norm). The system is feasible where the solved
rows are surrounded by complete supports or by free rows (a free surface, whose rows absorb what a closed boundary
could not: on a bounded set with every row solved, sum_i w_i (moments_i) = -2 sum_i w_i (row sum_i) x_i^T
contradicts the targets). It is singular on a set periodic on every axis (q = const), with a consistent right-hand
side, which CG handles. What makes it slow is not that: smooth fields y = (phi, grad phi / 2) change A by second
differences only, so K acts on them like a fourth-order operator and CG needs about (L / h)^2 iterations on a set
of side L (measured: 750 / 4600 iterations at 20^2 / 40^2 particles, 30 % jitter, +-30 % h). A multigrid over
those smooth fields is the way to large sets; it is not built.
"""

import math

import numpy as np

#: the exact stage's tolerance per dtype: every solved row's constraint residual (dimensionless) at most this
MOMENT_TOL = {"float64": 1e-10, "float32": 1e-5}

#: the exact stage's iteration budget where the caller gives none
MOMENT_MAXITER = 40000

#: the longest CG cycle between two true residuals (a cycle whose true residual is ten times the best so far is
#: undone and ends the solve)
CYCLE = 5000


def moment_norms(R: np.ndarray, n: int, w: np.ndarray) -> np.ndarray:
    """Per row, |moments - I|_F from the moment part of a residual of the stage's system (R: its 4 n vectors as
    float64, -W R: rows, then the three columns of the moments; w the weights)."""
    return np.sqrt(np.sum(R[n:].reshape(3, n, 3) ** 2, axis=(0, 2))) / w


class _Worst:
    """max over the solved rows of max(|row sum| h_i, |moments - I|_F) from a residual array of the stage's system
    (host read); the weights, smoothing lengths and solved rows are read once (fixed within a cycle)."""

    def __init__(self, solver):
        self.n, self.mask = solver.n, solver.mask.numpy() != 0
        self.w = solver.w.numpy().astype(np.float64)
        self.wh = self.w / solver.h.numpy().astype(np.float64)

    def __call__(self, r) -> float:
        if not self.mask.any():
            return 0.0
        R = r.numpy().astype(np.float64)
        rows = np.linalg.norm(R[: self.n], axis=1) / self.wh
        return float(np.maximum(rows, moment_norms(R, self.n, self.w))[self.mask].max())


def solve_moments_exact(solver, grad_h, B, maxiter: int, check_every: int, after_apply) -> int:
    """Cycles of (true residual, CG to half the tolerance, apply) until every solved row meets the constraints to
    ``solver.moment_tol``, the budget is spent, or two cycles in a row do not halve the true residual (the round-off
    floor of this set in this precision). A cycle that leaves the true residual ten times above the best so far (CG
    diverging on a nearly inconsistent system: volumes that do not integrate, docs/sphinx.md §2) is undone and ends
    the solve: the correction kept is the best one found. Sets ``solver.moment_converged``; returns the
    iterations."""
    tol = solver.moment_tol
    floor = 1e3 * float(np.finfo(solver.dtype).eps)
    it, prev, slow = 0, math.inf, 0
    best_res, best_y = math.inf, None
    while True:
        solver.prepare_moments(grad_h, B)
        worst = _Worst(solver)
        res = worst(solver.m_r)
        if not res <= 10.0 * best_res:  # far worse than before the last cycle: restore that correction and stop
            solver.q.assign(best_y)
            solver.prepare_moments(grad_h, B)
            res = _Worst(solver)(solver.m_r)
            break
        if res < best_res:
            best_res, best_y = res, solver.q.numpy().copy()
        slow = slow + 1 if res > 0.5 * prev else 0
        prev = res
        if res <= tol or it >= maxiter or slow >= 2:
            break
        it = _cycle(solver, worst, it, maxiter, check_every, tol, floor)
        solver.apply_moments()
        if after_apply is not None:
            after_apply()
    solver.moment_converged = res <= tol
    return it


def _cycle(solver, worst, it: int, maxiter: int, check_every: int, tol: float, floor: float) -> int:
    """CG iterations from the current true residual until the recursive one is half the tolerance, plateaus at
    round-off or is no longer finite, or CYCLE iterations or the budget are spent; returns the iterations."""
    start, best, flat = it, math.inf, 0
    stop = min(maxiter, it + CYCLE)
    while it < stop:
        if it > start:
            r = worst(solver.m_r)
            if r <= 0.5 * tol or not math.isfinite(r):
                break
            flat = flat + 1 if r > 0.5 * best else 0
            best = min(best, r)
            if flat >= 20 and r <= floor:
                break  # a plateau at round-off: restart from the true residual
        k = min(check_every, stop - it)
        solver.iterate_moments(k)
        it += k
    return it
