# NOTE: no `from __future__ import annotations` here: Warp must evaluate kernel annotations.
"""The row-sum correction: per-particle vectors q that make an antisymmetric pair gradient sum to zero.

An operator whose pair terms read ``p.q_i``, ``p.q_j`` (and ``p.psi_ij``) declares a flux pair gradient of the form

    A_ij = A0_ij + (q_i - q_j) psi_ij,        A0_ij = -A0_ji,  psi_ij = psi_ji = |dW/dr(r_ij, max(h_i, h_j))|,

which stays antisymmetric for any q. The factory chooses q so that the rows sum to zero,

    rho_i(q) = sum_j w_j A_ij = b_i + (L q)_i = 0,   b_i = sum_j w_j A0_ij,   (L q)_i = sum_j w_j psi_ij (q_i - q_j),

on every particle whose support is complete. A is affine in q, so from the current q each solve finds the change
dq with L dq = -rho(q) (dq = 0 on the rows left free, whose q a scheme may set, e.g. the mirror images of ghost
particles): a warm start is the current q, and a solve can be repeated on a moving set. Then sum_j w_j (f_i + f_j) A_ij
is conservative (antisymmetry) and
exact for constants (zero rows), and sum_j w_j (f_j - f_i) A_ij is its exact negative adjoint. The system is solved
in its symmetric form M q = -W b, M = W L (positive semi-definite; its null space, the constants, is orthogonal to
W b because sum_i w_i b_i = 0 by antisymmetry), by Jacobi-preconditioned conjugate gradients on the device: every
matrix-vector product is a gather pass, every dot product a device reduction in float64, no host synchronisation
inside the iterations (a scheme can replay them in a captured step). Particles with a truncated support (a free
surface: Shepard sum sum_j w_j W(r_ij, h_i) below ``surface_threshold``) keep q = 0 and their row residual — no
operator can be both conservative and exact for constants there without boundary terms (docs/theory.md §2.7).

An operator whose pair terms also read ``p.Q_i``, ``p.Q_j`` (the first-moment correction, docs/theory.md §2.7)
has the flux pair gradient

    A_ij = A0_ij + psi_ij [q_i - q_j + (Q_i + Q_j) x_ji],        x_ji = x_j - x_i,

still antisymmetric for any q and 3x3 matrices Q, and the aim is also sum_j w_j A_ij x_ji^T = I (the identity on
the set's dimensions): with zero rows, the weak form sum_j w_j (f_i + f_j) A_ij is then exact for linear fields.
The exact system is singular and, on irregular sets with h ~ 1.3 dx, slightly infeasible (dependent constraints),
so it is solved in two stages (the smallest correction in the pair norm sum w_i w_j |dA_ij|^2 / psi_ij):

1. rows and moments in regularised least squares: (K + mu D) y = -W R(y) - mu D y over y = (q, Q), K = W G Psi G^T W
   the symmetric positive-semi-definite matrix of both constraint sets, D its diagonal, R the constraint residual
   (rows, moments - I); the same Jacobi-preconditioned CG on 4 vectors per particle (q and the three columns of
   Q: the correction array holds n vectors q, then n first columns, n second, n third: column c of Q_k at
   (c + 1) n + k, see :func:`correction_slots`);
2. the rows exactly on top: the row-sum solve above with Q held fixed (its q adds to stage 1's).

mu (default 1e-2) bounds the correction where constraints conflict; moments that can be met are met to about mu
times their initial error per solve.
"""

import math
import time

import numpy as np
import warp as wp

from ..base.failures import blocks
from ..base.types import warp_types
from .cg_device import DeviceCG
from .moment_exact import MOMENT_MAXITER, MOMENT_TOL, moment_norms, solve_moments_exact
from .moment_kernels import moment_matvec_args, moment_matvec_kernel, moment_regularisation, refuse_undifferentiable
from .rowsum_kernels import (cg_kernels, check_kernel, correction_slots, mask_kernel, matvec_args, matvec_kernel,
                             system_args, system_kernel)
from .solve_report import SolveReport
from .spec import operator_info

#: a CG cycle of the row solve restarts from the true residual after this many checks (check_every iterations
#: each) without halving its best recursive residual, where that residual is near round-off (_roundoff_level);
#: two cycles in a row that do not halve the true residual end the solve as stalled (SolveReport.stalled)
STALL_CHECKS = 20


class RowSumSolver(DeviceCG):
    """The row-sum correction q of one operator on one particle set (grid, positions x, smoothing lengths h, weights
    w). Rows i >= rows are left free; mirror_of (an int array: ghost k = rows + g mirrors particle mirror_of[g])
    couples them as odd mirror images in the system, so a scheme with mirror ghosts solves the coupled problem
    (and mirrors q into the ghosts after each apply). ``prepare(grad_h, B)`` assembles the system of the current
    geometry and q, ``iterate(k)`` runs k CG iterations on the device, ``apply()`` adds the change to q (all device
    work, for a scheme's step); ``solve(...)`` repeats them to a tolerance with host checks; ``residual()`` reads the
    row residual. An operator with the first-moment correction (needs_moments) gets stage 1 first, in ``solve``,
    ``step`` and ``update`` (``moment_mu``: its regularisation); ``q`` then holds the q vectors and the columns of Q."""

    def __init__(self, operator: str, kernel: str, dim: int, periodic: tuple, dtype: str, grid, x, h, w,
                 surface_threshold: float = 0.0, ordered: bool = False, rows: int | None = None, mirror_of=None,
                 moment_mu: float = 1e-2):
        self.operator, self.dtype, self.grid, self.x, self.h, self.w = operator, dtype, grid, x, h, w
        self.n = n = grid.n
        self.device = grid.device
        T, vec, mat = warp_types(dtype)
        self.T = T
        spec = operator_info(operator)
        self.moments = spec.needs_moments
        self.rowk = system_kernel(operator, kernel, dim, tuple(periodic), dtype, ordered)
        self.mvk = matvec_kernel(kernel, dim, tuple(periodic), dtype, ordered)
        (self.dot_partial, self.dot_finish, self.start_k, self.advance_k, self.direction_k, self.shift_k,
         self.stop_k, self.apply_k) = cg_kernels(dtype)
        # iterations stop where r.z falls below stop_rel times its value for q = 0 (norm 1e-14 / 3e-6 of it)
        self.stop_rel = 1e-28 if dtype == "float64" else 1e-11
        self._reference, self._commands, self._record = False, {}, wp.get_device(self.device).is_cpu
        z = lambda m=n: wp.zeros(m, dtype=vec, device=self.device)  # noqa: E731
        self.q = z(correction_slots(spec) * n)
        self.dq, self.r, self.z, self.p, self.Mp, self.rhs = z(), z(), z(), z(), z(), z()
        self.diag = wp.ones(n, dtype=T, device=self.device)
        self.mask = wp.zeros(n, dtype=wp.int32, device=self.device)
        self.scalars = wp.zeros(4, dtype=wp.float64, device=self.device)  # r.z, p.Mp, new r.z, stopping level
        self.nb = blocks(n)
        self.partials = wp.zeros(self.nb, dtype=wp.float64, device=self.device)
        a = self.row_args = system_args(dtype)()
        a.w, a.h, a.q, a.n, a.surface_threshold, a.mu = w, h, self.q, n, T(surface_threshold), T(0.0)
        a.rows = n if rows is None else int(rows)
        self.rows = a.rows
        self.tol = 1e-6  # the per-step check's tolerance (schemes set it)
        self.report = None  # the first solve of step() (None: not yet)
        a.rhs, a.diag, a.mask = self.rhs, self.diag, self.mask
        m = self.mv_args = matvec_args(dtype)()
        m.w, m.mask, m.x, m.out, m.rows = w, self.mask, self.p, self.Mp, self.rows
        m.reflect = int(mirror_of is not None)
        m.mother = mirror_of if mirror_of is not None else wp.zeros(1, dtype=wp.int32, device=self.device)
        # the exact first-moment stage (moment_solve="exact", :mod:`.moment_exact`) has no regularisation
        self.exact = self.moments and spec.moment_solve == "exact"
        self.moment_mu = 0.0 if self.exact else moment_regularisation(moment_mu)
        self.moment_tol, self.moment_maxiter, self.moment_converged = MOMENT_TOL[dtype], MOMENT_MAXITER, True
        if self.moments:  # stage 1: 4 vectors per particle (q and the columns of Q)
            N = self.N = 4 * n
            self.mk = system_kernel(operator, kernel, dim, tuple(periodic), dtype, ordered, moments=True)
            self.mmvk = moment_matvec_kernel(kernel, dim, tuple(periodic), dtype, ordered)
            self.m_dq, self.m_r, self.m_z, self.m_p, self.m_Mp, self.m_rhs = (z(N) for _ in range(6))
            self.m_diag = wp.ones(N, dtype=T, device=self.device)
            self.m_scalars = wp.zeros(4, dtype=wp.float64, device=self.device)
            self.m_nb = blocks(N)
            self.m_partials = wp.zeros(self.m_nb, dtype=wp.float64, device=self.device)
            # stage 1 stops where r.z falls below m_stop_rel times the r.z of the moment target alone (W I_d over
            # the diagonal: the scale of the problem, not of the first residual, which is round-off on a lattice):
            # a regularised solution to 1e-6 (float64) / 1e-4 (float32) of the target in norm, far inside the
            # regularisation's own effect
            self.m_stop_rel = (1e-12 if dtype == "float64" else 1e-8) if not self.exact else \
                (1e-30 if dtype == "float64" else 1e-14)  # exact: host checks of the residual decide
            self.dim = int(dim)
            self._m_reference = False
            ma = self.m_args = system_args(dtype)()
            ma.w, ma.h, ma.q, ma.n, ma.rows = w, h, self.q, n, self.rows
            ma.surface_threshold, ma.mu = T(surface_threshold), T(self.moment_mu)
            ma.rhs, ma.diag, ma.mask = self.m_rhs, self.m_diag, self.mask
            mm = self.m_mv_args = moment_matvec_args(dtype)()
            mm.w, mm.mask, mm.x, mm.out, mm.diag = w, self.mask, self.m_p, self.m_Mp, self.m_diag
            mm.mu_frac, mm.n, mm.rows = T(self.moment_mu / (1.0 + self.moment_mu)), n, self.rows
            mm.mother, mm.reflect = m.mother, m.reflect

    @property
    def kernels(self) -> list:
        """Every Warp kernel the solve launches (to compile them before a run)."""
        ks = [self.rowk, self.mvk, self.dot_partial, self.dot_finish, self.start_k, self.advance_k,
              self.direction_k, self.shift_k, self.stop_k, self.apply_k]
        return ks + ([self.mk, self.mmvk] if self.moments else [])

    def cell_arrays(self, name: str = "row_sum_q") -> dict:
        """The correction as per-particle arrays for a CellOrder (q, and the three column blocks of Q): a sort
        permutes each block like any other per-particle array."""
        n = self.n
        blocks_ = {name: (self.q[:n], "vec")}
        if self.moments:
            blocks_.update({f"{name}_Q{c}": (self.q[(c + 1) * n:(c + 2) * n], "vec") for c in range(3)})
        return blocks_

    def prepare(self, grad_h, B) -> None:
        """The system of the current geometry (neighbours already built) and the current q: rhs = -W rho(q)."""
        a = self.row_args
        a.grad_h, a.B = grad_h, B
        self.rowk.launch(self.grid, self.x, self.h, a)
        d = self.device
        wp.launch(self.start_k, dim=self.n, inputs=[self.rhs, self.diag, self.dq, self.r, self.z, self.p], device=d)
        self._dot(self.r, self.z, 0)
        if not self._reference:  # the first prepare, from q = 0 (a fresh solver): the stopping level's reference
            wp.launch(self.stop_k, dim=1, inputs=[self.scalars, wp.float64(self.stop_rel)], device=d)
            self._reference = True

    def iterate(self, iterations: int) -> None:
        """k Jacobi-preconditioned CG iterations on the change dq (device work only)."""
        self._cg(iterations, lambda: self.mvk.launch(self.grid, self.x, self.h, self.mv_args), self.n,
                 self.partials, self.scalars, self.p, self.Mp, self.diag, self.dq, self.r, self.z)

    def apply(self) -> None:
        """q <- q + dq."""
        wp.launch(self.apply_k, dim=self.n, inputs=[self.dq, self.q], device=self.device)

    # stage 1 of the first-moment correction: the same three steps on the (q, Q) unknowns

    def prepare_moments(self, grad_h, B) -> None:
        """Stage 1's regularised system at the current (q, Q)."""
        a, d = self.m_args, self.device
        a.grad_h, a.B = grad_h, B
        self.mk.launch(self.grid, self.x, self.h, a)
        wp.launch(self.start_k, dim=self.N, inputs=[self.m_rhs, self.m_diag, self.m_dq, self.m_r, self.m_z,
                                                    self.m_p], device=d)
        self._dot(self.m_r, self.m_z, 0, self.N, self.m_partials, self.m_scalars)
        if not self._m_reference:  # the first prepare (at set-up, host reads allowed): the stopping level
            mask = self.mask.numpy() != 0
            diag = self.m_diag.numpy().astype(np.float64)[self.n:].reshape(3, self.n)[: self.dim, mask]
            w2 = self.w.numpy().astype(np.float64)[mask] ** 2
            level = self.m_stop_rel * float(np.sum(w2[None, :] / diag))
            sc = self.m_scalars.numpy()
            sc[3] = max(level, 1e-300)
            self.m_scalars.assign(sc)
            self._m_reference = True

    def iterate_moments(self, iterations: int) -> None:
        """Stage 1 of the first-moment correction: `iterations` CG iterations on the (q, Q) system (device work
        only; :meth:`apply_moments` adds the change)."""
        self._cg(iterations, lambda: self.mmvk.launch(self.grid, self.x, self.h, self.m_mv_args), self.N,
                 self.m_partials, self.m_scalars, self.m_p, self.m_Mp, self.m_diag, self.m_dq, self.m_r, self.m_z)

    def apply_moments(self) -> None:
        """(q, Q) <- (q, Q) + stage 1's change."""
        wp.launch(self.apply_k, dim=self.N, inputs=[self.m_dq, self.q], device=self.device)

    def moment_residual(self, grad_h, B) -> tuple:
        """(max, RMS, rows above moment_tol) over the solved rows of ``|sum_j w_j A_ij x_ji^T - I|`` (Frobenius) at
        the current (q, Q): reads the plain residual of stage 1's system (one pass)."""
        a = self.m_args
        a.grad_h, a.B, a.mu = grad_h, B, self.T(0.0)
        try:
            self.mk.launch(self.grid, self.x, self.h, a)
        finally:
            a.mu = self.T(self.moment_mu)
        mask = self.mask.numpy() != 0
        if not mask.any():
            return 0.0, 0.0, 0
        err = moment_norms(self.m_rhs.numpy().astype(np.float64), self.n, self.w.numpy().astype(np.float64))[mask]
        return float(err.max()), float(np.sqrt(np.mean(err * err))), int(np.sum(err > self.moment_tol))

    def _solve_moments(self, grad_h, B, maxiter: int, check_every: int, after_apply) -> int:
        """Stage 1 to its stopping level (r.z below m_stop_rel times the moment target's, set by the first
        prepare_moments; exact: every solved row to moment_tol); returns the iterations."""
        if self.exact:
            return solve_moments_exact(self, grad_h, B, max(maxiter, self.moment_maxiter), check_every, after_apply)
        self.prepare_moments(grad_h, B)
        it = 0
        while it < maxiter:
            sc = self.m_scalars.numpy()
            if sc[0] <= sc[3]:
                break
            k = min(check_every, maxiter - it)
            self.iterate_moments(k)
            it += k
        self.apply_moments()
        if after_apply is not None:
            after_apply()
        return it

    def check(self, clock, failures, n: int) -> None:
        """Record a failure for every particle below n whose row residual exceeds tol after the last solve (device
        work: a scheme calls it in its health check)."""
        wp.launch(check_kernel(self.dtype), dim=n, inputs=[self.r, self.w, self.h, self.mask, self.T(self.tol),
                                                             clock.clock, clock.counter, *failures.arrays],
                  device=self.device)

    def residual(self) -> float:
        """``max_i |rho_i| h_i`` over the solved rows after the iterations so far (the CG's residual; dimensionless;
        the weak operator's zero-order residual is twice it)."""
        mask = self.mask.numpy() != 0
        if not mask.any():
            return 0.0
        r = self.r.numpy()[mask].astype(np.float64)
        rho = np.linalg.norm(r, axis=1) / self.w.numpy()[mask].astype(np.float64)
        return float(np.max(rho * self.h.numpy()[mask].astype(np.float64)))

    def solve(self, grad_h, B, tol: float, maxiter: int, check_every: int = 10, after_apply=None) -> SolveReport:
        """Iterate to ``max_i |rho_i| h_i <= tol``: cycles of prepare (the true residual of the current q), CG
        iterations checked every check_every on the host, apply; after_apply() (e.g. mirroring ghosts) runs after
        each cycle. Converged when a fresh prepare finds the residual below tol. With the first-moment correction,
        stage 1 runs first (to its own stopping level, at most maxiter iterations)."""
        t0 = time.perf_counter()
        mit = self._solve_moments(grad_h, B, maxiter, check_every, after_apply) if self.moments else 0
        it = 0
        prev, slow = math.inf, 0
        while True:
            self.prepare(grad_h, B)
            res = self.residual()
            slow = slow + 1 if res > 0.5 * prev else 0
            prev = res
            if res <= tol or it >= maxiter or slow >= 2:
                break
            start, best, flat = it, math.inf, 0
            while it < maxiter:
                if it > start:
                    r = self.residual()
                    if r <= tol:
                        break
                    flat = flat + 1 if r > 0.5 * best else 0
                    best = min(best, r)
                    if flat >= STALL_CHECKS and r <= self._roundoff_level():
                        break  # a plateau at round-off: restart from the true residual (the loop above decides)
                k = min(check_every, maxiter - it)
                self.iterate(k)
                it += k
            self.apply()
            if after_apply is not None:
                after_apply()
        mask = self.mask.numpy()
        mres = self.moment_residual(grad_h, B) if self.moments else (0.0, 0.0, 0)
        wp.synchronize_device(self.device)
        return SolveReport(it, res, int(mask.sum()), int(self.n - mask.sum()), time.perf_counter() - t0,
                           res <= tol, mit, *mres[:2], stalled=res > tol and slow >= 2, q_max=self._q_max(),
                           moment_inexact=mres[2] if self.exact else 0, moment_exact=self.exact,
                           floor=self._roundoff_level(), tol=tol)

    def _q_max(self, with_dq: bool = False) -> float:
        """max_i |q_i| (component-wise; with_dq: a bound of |q_i + dq_i| in mid-cycle). Reads the device."""
        if not self.n:
            return 0.0
        a = np.abs(self.q.numpy()[: self.n])
        return float((a + np.abs(self.dq.numpy()[: self.n])).max() if with_dq else a.max())

    def _roundoff_level(self) -> float:
        """A generous bound of the residual's round-off floor: 1e4 eps (1 + max |q + dq|) (the row sums add terms of
        the size of the correction; eps of the solve's dtype). Reads q (only where a cycle has plateaued)."""
        return 1e4 * float(np.finfo(self.dtype).eps) * (1.0 + self._q_max(with_dq=True))

    def update(self, grad_h, B, iterations: int, after_apply=None) -> None:
        """Warm-started device iterations from the last correction (a moving set's right-hand side): stage 1 (if
        any) then the rows, `iterations` CG iterations each; after_apply() after each stage."""
        if self.moments:
            self.prepare_moments(grad_h, B)
            self.iterate_moments(iterations)
            self.apply_moments()
            if after_apply is not None:
                after_apply()
        self.prepare(grad_h, B)
        self.iterate(iterations)
        self.apply()
        if after_apply is not None:
            after_apply()

    def step(self, grad_h, B, iterations: int, start_tol: float = 1e-10, start_maxiter: int = 10000):
        """The correction of one right-hand side of a moving-particle scheme: the first call (at set-up, on the
        host) solves to start_tol and raises ConvergenceError if it cannot; later calls run `iterations`
        warm-started device iterations from the last q (the scheme's health check reads the residual)."""
        if self.report is None:
            self.report = self.solve(grad_h, B, start_tol, start_maxiter)
            if not self.report.usable:
                raise self.report.refusal(self.operator, start_tol, None, "check the initial particles for isolated "
                                                                          "ones")
            return
        self.update(grad_h, B, iterations)

    def adjoint_solve(self, g, tol: float = None, maxiter: int = 5000, check_every: int = 10):
        """The adjoint of the solve: lambda with M lambda = g on the solved rows (lambda = 0 on free rows), M the
        system matrix w_i sum_j w_j psi_ij (.)_ij of the last solve. M is symmetric, so this is the same Jacobi-
        preconditioned CG with g as its right-hand side (g: dL/dq, a Warp vec3 array in slot order). On a set
        periodic on every axis M is singular (constants); g is orthogonal to them (the operator reads q only
        through q_i - q_j) and so is what the solution is used for, so CG's solution serves. Returns
        (lambda, SolveReport) with the residual ``|r| / |g|`` (tol: relative, default 1e-12 in float64, 1e-5 in
        float32). Not for the first-moment correction (its two regularised stages have no such adjoint here)."""
        refuse_undifferentiable(self.operator)
        t0 = time.perf_counter()
        d, n = self.device, self.n
        T, vec, _ = warp_types(self.dtype)
        tol = float(tol if tol is not None else (1e-12 if self.dtype == "float64" else 1e-5))
        z = lambda: wp.zeros(n, dtype=vec, device=d)  # noqa: E731
        lam, r, zz, p, Mp, rhs = z(), z(), z(), z(), z(), z()
        wp.launch(mask_kernel(self.dtype), dim=n, inputs=[g, self.mask, rhs], device=d)
        s = wp.zeros(4, dtype=wp.float64, device=d)
        partials = wp.zeros(self.nb, dtype=wp.float64, device=d)
        m = matvec_args(self.dtype)()
        m.w, m.mask, m.x, m.out, m.rows = self.w, self.mask, p, Mp, self.rows
        m.reflect, m.mother = self.mv_args.reflect, self.mv_args.mother
        wp.launch(self.start_k, dim=n, inputs=[rhs, self.diag, lam, r, zz, p], device=d)
        self._dot(r, r, 1, n, partials, s, record=False)
        g2 = float(s.numpy()[1])
        if g2 == 0.0:
            return lam, SolveReport(0, 0.0, int(self.mask.numpy().sum()), int(n - self.mask.numpy().sum()),
                                    time.perf_counter() - t0, True)
        self._dot(r, zz, 0, n, partials, s, record=False)
        wp.launch(self.stop_k, dim=1, inputs=[s, wp.float64(self.stop_rel)], device=d)
        it, res = 0, 1.0
        while it < maxiter:
            k = min(check_every, maxiter - it)
            self._cg(k, lambda: self.mvk.launch(self.grid, self.x, self.h, m), n, partials, s, p, Mp, self.diag,
                     lam, r, zz, record=False)
            it += k
            rn = r.numpy().astype(np.float64)
            res = float(np.sqrt(np.sum(rn * rn) / g2))
            sc = s.numpy()
            if res <= tol or sc[0] <= sc[3]:  # converged, or at the level where CG would iterate on round-off
                break
        mask = self.mask.numpy()
        return lam, SolveReport(it, res, int(mask.sum()), int(n - mask.sum()), time.perf_counter() - t0,
                                res <= tol)
