# NOTE: no `from __future__ import annotations` here: Warp must evaluate kernel annotations.
"""The kernels of the row-sum solve: residual, Jacobi-preconditioned CG on the device, the check.

See :mod:`warp_sph.ops.rowsum` for the system; every matrix-vector product is a gather pass, every dot product a
device reduction in float64."""

import functools

import warp as wp

from ..base.failures import BLOCK, failure_recorder, register_failure
from ..base.types import warp_types
from ..kernels import kernel_functions
from ..neighbours.gather import gather_kernel, pair_geometry
from .context import context_func, inputs_for, odd_image, particle_inputs_struct
from .spec import OPERATORS, operator_info


@functools.cache
def system_args(dtype: str):
    """The arguments of the system kernel (:func:`system_kernel`): the row-sum solve's, and the first-moment
    solve's (n, mu; 4 n vectors in rhs and diag)."""
    T, vec, mat = warp_types(dtype)

    @wp.struct
    class SystemArgs:
        w: wp.array(dtype=T)
        h: wp.array(dtype=T)
        grad_h: wp.array(dtype=vec)
        B: wp.array(dtype=mat)
        q: wp.array(dtype=vec)  # the current correction: n vectors q (then the columns of Q, n per column)
        n: int
        rows: int  # rows i >= rows are left free (e.g. ghost particles, whose q the scheme sets)
        surface_threshold: T
        mu: T  # first moments: the regularisation (0: the plain residual, what moment_residual reads)
        rhs: wp.array(dtype=vec)  # -w_i rho_i(q) (moments: -W R(y) - mu D y, 4 n) on solved rows, 0 on free rows
        diag: wp.array(dtype=T)  # the diagonal of M (moments: (1 + mu) D, 4 n); 1 on free rows
        mask: wp.array(dtype=wp.int32)  # 1: the row is solved for (complete support)

    return SystemArgs


def flux_owner(operator: str) -> str:
    """The operator whose name keys the row-sum kernels of `operator`: a weak / strong pair shares one flux pair
    gradient, so one set of solver kernels (the first name of the two), compiled once for both."""
    spec = operator_info(operator)
    partner = spec.adjoint
    if partner and partner in OPERATORS and operator_info(partner).flux_pair is spec.flux_pair:
        return min(spec.name, partner)
    return spec.name


def system_kernel(operator: str, kernel: str, dim: int, periodic: tuple, dtype: str, ordered: bool,
                  moments: bool = False):
    """See :func:`_system_kernel` (keyed by the flux pair's owner, :func:`flux_owner`)."""
    return _system_kernel(flux_owner(operator), kernel, dim, tuple(periodic), dtype, ordered, bool(moments))


def residual_kernel(operator: str, kernel: str, dim: int, periodic: tuple, dtype: str, ordered: bool):
    """See :func:`_residual_kernel` (keyed by the flux pair's owner, :func:`flux_owner`)."""
    return _residual_kernel(flux_owner(operator), kernel, dim, tuple(periodic), dtype, ordered)


@functools.cache
def _system_kernel(operator: str, kernel: str, dim: int, periodic: tuple, dtype: str, ordered: bool, moments: bool):
    """The system at the current correction, per particle: the row sum rho_i(q) = sum_j w_j A_ij (the operator's
    flux pair with the current q), the diagonal w_i sum_j w_j psi_ij of M and the Shepard test that decides which
    rows are solved for; writes rhs = -w_i rho_i (0 on free rows), diag, mask.

    moments (stage 1 of the first-moment correction, at the current (q, Q)): also the first moments
    M_i = sum_j w_j A_ij x_ji^T and the diagonal of K for the columns of Q (w_i sum_j w_j psi_ij x_ji,c^2); writes
    rhs = -w_i (b_i, M_i - I) - mu D y and diag = (1 + mu) D over the 4 n unknowns."""
    spec = operator_info(operator)
    T, vec, mat = warp_types(dtype)
    context = context_func(operator, kernel, dim, dtype)
    inputs = inputs_for(spec, dtype)
    kf = kernel_functions(kernel, dim, dtype)
    flux = spec.flux_pair
    Args = system_args(dtype)
    D = int(dim)

    @wp.struct
    class Acc:
        inputs: particle_inputs_struct(dtype)
        b: vec
        M: mat  # (moments only)
        d: T
        e: vec  # (moments only)
        shepard: T

    @wp.func
    def init(a: Args, i: int):
        s = Acc()
        s.inputs = inputs(a.grad_h, a.B, a.q, i)
        s.shepard = a.w[i] * kf.W(T(0.0), a.h[i])
        return s

    @wp.func
    def pair(a: Args, p: pair_geometry(dtype), s: Acc):
        wj = a.w[p.j]
        c = context(p, a.w[p.i], wj, s.inputs, inputs(a.grad_h, a.B, a.q, p.j))
        A = flux(c)
        s.b = s.b + wj * A
        if wp.static(moments):
            xji = -p.x_ij
            s.M = s.M + wj * wp.outer(A, xji)
            s.e = s.e + (wj * c.psi_ij) * wp.cw_mul(xji, xji)
        s.d = s.d + wj * c.psi_ij
        s.shepard = s.shepard + wj * kf.W(p.r, p.h_i)
        return s

    @wp.func
    def finish(a: Args, i: int, s: Acc):
        wi = a.w[i]
        if i < a.rows and s.shepard >= a.surface_threshold and s.d > T(0.0):
            if wp.static(moments):
                dq = wi * s.d
                a.rhs[i] = -wi * s.b - (a.mu * dq) * s.inputs.q
                a.diag[i] = (T(1.0) + a.mu) * dq
                R = wp.transpose(s.M)  # row c: column c of the moments
                Qt = wp.transpose(s.inputs.Q)
                for c in range(3):
                    dc = wi * s.e[c]
                    if dc > T(0.0):
                        target = vec()
                        if c < wp.static(D):
                            target[c] = T(1.0)
                        a.rhs[(c + 1) * a.n + i] = -wi * (R[c] - target) - (a.mu * dc) * Qt[c]
                        a.diag[(c + 1) * a.n + i] = (T(1.0) + a.mu) * dc
                    else:
                        a.rhs[(c + 1) * a.n + i] = vec()
                        a.diag[(c + 1) * a.n + i] = T(1.0)
            else:
                a.rhs[i] = -wi * s.b
                a.diag[i] = wi * s.d
            a.mask[i] = 1
        else:
            a.rhs[i] = vec()
            a.diag[i] = T(1.0)
            if wp.static(moments):
                for c in range(3):
                    a.rhs[(c + 1) * a.n + i] = vec()
                    a.diag[(c + 1) * a.n + i] = T(1.0)
            a.mask[i] = 0

    name = "moment_system" if moments else "row_sum"
    return gather_kernel(f"{name}_{operator}", dtype, periodic, ordered, Args, init, pair, finish)


@functools.cache
def residual_args(dtype: str):
    T, vec, mat = warp_types(dtype)

    @wp.struct
    class ResidualArgs:
        w: wp.array(dtype=T)
        grad_h: wp.array(dtype=vec)
        B: wp.array(dtype=mat)
        q: wp.array(dtype=vec)  # held fixed: the solved correction
        mask: wp.array(dtype=wp.int32)  # the rows solved for (from the solve)
        out: wp.array(dtype=vec)  # F_i = w_i sum_j w_j A_ij on solved rows, 0 on free rows

    return ResidualArgs


@functools.cache
def _residual_kernel(operator: str, kernel: str, dim: int, periodic: tuple, dtype: str, ordered: bool):
    """The backward-enabled residual F_i = w_i rho_i(q) = w_i sum_j w_j A_ij of the row-sum system on the rows
    solved for, as a function of the geometry (x, h, w, grad h, B) at a fixed q: what the implicit-function adjoint
    of the solve differentiates (dL/dtheta = -lambda . dF/dtheta with M lambda = dL/dq, see
    :meth:`RowSumSolver.adjoint_solve`). Same pair terms as :func:`system_kernel`."""
    spec = operator_info(operator)
    T, vec, mat = warp_types(dtype)
    context = context_func(operator, kernel, dim, dtype)
    inputs = inputs_for(spec, dtype)
    flux = spec.flux_pair
    Args = residual_args(dtype)

    @wp.struct
    class Acc:
        inputs: particle_inputs_struct(dtype)
        b: vec

    @wp.func
    def init(a: Args, i: int):
        s = Acc()
        s.inputs = inputs(a.grad_h, a.B, a.q, i)
        return s

    @wp.func
    def pair(a: Args, p: pair_geometry(dtype), s: Acc):
        wj = a.w[p.j]
        c = context(p, a.w[p.i], wj, s.inputs, inputs(a.grad_h, a.B, a.q, p.j))
        s.b = s.b + wj * flux(c)
        return s

    @wp.func
    def finish(a: Args, i: int, s: Acc):
        if a.mask[i] != 0:
            a.out[i] = a.w[i] * s.b
        else:
            a.out[i] = vec()

    return gather_kernel(f"row_sum_residual_{operator}", dtype, periodic, ordered, Args, init, pair, finish,
                         differentiable=True)


@functools.cache
def mask_kernel(dtype: str):
    """g_i <- g_i on solved rows, 0 on free rows (the right-hand side of the adjoint solve)."""
    T, vec, _ = warp_types(dtype)

    @wp.kernel(enable_backward=False, module="unique")
    def masked(g: wp.array(dtype=vec), mask: wp.array(dtype=wp.int32), out: wp.array(dtype=vec)):
        i = wp.tid()
        if mask[i] != 0:
            out[i] = g[i]
        else:
            out[i] = vec()

    return masked


@functools.cache
def matvec_args(dtype: str):
    T, vec, _ = warp_types(dtype)

    @wp.struct
    class MatvecArgs:
        w: wp.array(dtype=T)
        mask: wp.array(dtype=wp.int32)
        x: wp.array(dtype=vec)
        out: wp.array(dtype=vec)
        rows: int  # particles j >= rows are ghosts: x_j is 0, or the mirror image of x of their mother
        mother: wp.array(dtype=wp.int32)
        reflect: int

    return MatvecArgs


@functools.cache
def matvec_kernel(kernel: str, dim: int, periodic: tuple, dtype: str, ordered: bool):
    """out = M x: w_i sum_j w_j psi_ij (x_i - x_j) on solved rows (x_j = 0 for free j: the Dirichlet elimination
    keeps M symmetric; for a ghost j >= rows with reflect, x_j is its mother's x with the first component flipped,
    the odd mirror image, which keeps M symmetric for mirror ghosts), x_i on free rows."""
    T, vec, _ = warp_types(dtype)
    kf = kernel_functions(kernel, dim, dtype)
    Args = matvec_args(dtype)

    @wp.struct
    class Acc:
        xi: vec
        s: vec

    @wp.func
    def init(a: Args, i: int):
        s = Acc()
        s.xi = a.x[i]
        return s

    @wp.func
    def pair(a: Args, p: pair_geometry(dtype), s: Acc):
        psi = -kf.dWdr(p.r, wp.max(p.h_i, p.h_j))
        xj = vec()
        if p.j >= a.rows:
            if a.reflect != 0:
                m = a.mother[p.j - a.rows]
                if a.mask[m] != 0:
                    xj = odd_image(a.x[m])
        elif a.mask[p.j] != 0:
            xj = a.x[p.j]
        s.s = s.s + (a.w[p.j] * psi) * (s.xi - xj)
        return s

    @wp.func
    def finish(a: Args, i: int, s: Acc):
        if a.mask[i] != 0:
            a.out[i] = a.w[i] * s.s
        else:
            a.out[i] = s.xi

    return gather_kernel("row_sum_matvec", dtype, periodic, ordered, Args, init, pair, finish)


@functools.cache
def cg_kernels(dtype: str):
    """Element-wise and reduction kernels of the device conjugate-gradient iteration (vec3 unknowns, float64 dots)."""
    T, vec, _ = warp_types(dtype)
    F = wp.float64

    @wp.kernel(enable_backward=False, module="unique")
    def dot_partial(a: wp.array(dtype=vec), b: wp.array(dtype=vec), n: int, out: wp.array(dtype=F)):
        k = wp.tid()
        start = k * BLOCK
        end = wp.min(start + BLOCK, n)
        s = F(0.0)
        for i in range(start, end):
            ai = a[i]
            bi = b[i]
            s += F(ai[0]) * F(bi[0]) + F(ai[1]) * F(bi[1]) + F(ai[2]) * F(bi[2])
        out[k] = s

    @wp.kernel(enable_backward=False, module="unique")
    def dot_finish(partials: wp.array(dtype=F), nb: int, out: wp.array(dtype=F), slot: int):
        s = F(0.0)
        for k in range(nb):
            s += partials[k]
        out[slot] = s

    @wp.kernel(enable_backward=False, module="unique")
    def start(rhs: wp.array(dtype=vec), diag: wp.array(dtype=T), dq: wp.array(dtype=vec), r: wp.array(dtype=vec),
              z: wp.array(dtype=vec), p: wp.array(dtype=vec)):
        # dq = 0, r = rhs, z = p = r / diag
        i = wp.tid()
        ri = rhs[i]
        zi = ri / diag[i]
        dq[i] = vec()
        r[i] = ri
        z[i] = zi
        p[i] = zi

    @wp.kernel(enable_backward=False, module="unique")
    def apply(dq: wp.array(dtype=vec), q: wp.array(dtype=vec)):
        i = wp.tid()
        q[i] = q[i] + dq[i]

    @wp.kernel(enable_backward=False, module="unique")
    def advance(s: wp.array(dtype=F), p: wp.array(dtype=vec), Mp: wp.array(dtype=vec), diag: wp.array(dtype=T),
                q: wp.array(dtype=vec), r: wp.array(dtype=vec), z: wp.array(dtype=vec)):
        # s = [r.z, p.Mp, new r.z, stop]: alpha = r.z / p.Mp until r.z falls to the stopping level (iterating on
        # round-off past convergence would lose conjugacy and diverge)
        i = wp.tid()
        alpha = F(0.0)
        if s[1] > F(0.0) and s[0] > s[3]:
            alpha = s[0] / s[1]
        a = T(alpha)
        q[i] = q[i] + a * p[i]
        ri = r[i] - a * Mp[i]
        r[i] = ri
        z[i] = ri / diag[i]

    @wp.kernel(enable_backward=False, module="unique")
    def direction(s: wp.array(dtype=F), z: wp.array(dtype=vec), p: wp.array(dtype=vec)):
        i = wp.tid()
        beta = F(0.0)
        if s[0] > s[3]:
            beta = s[2] / s[0]
        p[i] = z[i] + T(beta) * p[i]

    @wp.kernel(enable_backward=False, module="unique")
    def shift(s: wp.array(dtype=F)):
        if s[0] > s[3]:
            s[0] = s[2]

    @wp.kernel(enable_backward=False, module="unique")
    def stop_level(s: wp.array(dtype=F), rel: F):
        # called after the r.z of the first (cold, q = 0) solve: later solves, warm-started, iterate while r.z
        # exceeds rel times that reference (iterating on round-off would lose conjugacy and diverge)
        s[3] = wp.max(rel * s[0], F(1.0e-300))

    return dot_partial, dot_finish, start, advance, direction, shift, stop_level, apply


def correction_slots(spec) -> int:
    """Vectors per particle in an operator's correction array: 1 (q) or 4 (q, then the columns of Q: column c of
    Q_k at (c + 1) n + k, so that each block is a per-particle array)."""
    return 4 if spec.needs_moments else 1


ROW_SUM_FAILURE = register_failure("row-sum correction", "the row-sum solve did not reach its tolerance "
                                   "(raise the scheme's row_sum_iterations, or use an operator without it)")


@functools.cache
def check_kernel(dtype: str):
    """Per particle i < n: record a failure where the row residual |rho_i| h_i of the last solve exceeds tol."""
    T, vec, _ = warp_types(dtype)
    record = failure_recorder(dtype)

    @wp.kernel(enable_backward=False, module="unique")
    def check(r: wp.array(dtype=vec), w: wp.array(dtype=T), h: wp.array(dtype=T), mask: wp.array(dtype=wp.int32),
              tol: T, clock: wp.array(dtype=T), counter: wp.array(dtype=wp.int32), fail_step: wp.array(dtype=wp.int32),
              fail_code: wp.array(dtype=wp.int32), fail_time: wp.array(dtype=T), fail_value: wp.array(dtype=T)):
        i = wp.tid()
        if fail_step[i] == 0 and mask[i] != 0:
            res = wp.length(r[i]) / w[i] * h[i]
            code = int(0)
            if not (res <= tol):
                code = ROW_SUM_FAILURE
            record(i, code, res, clock, counter, fail_step, fail_code, fail_time, fail_value)

    return check
