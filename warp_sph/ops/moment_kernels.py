# NOTE: no `from __future__ import annotations` here: Warp must evaluate kernel annotations.
"""The kernels of the first-moment solve (stage 1 of the first-moment correction, :mod:`.rowsum`):
rows and moments in regularised least squares, 4 vectors per particle (q and the three columns of Q)."""

import functools

import warp as wp

from ..base.errors import InputError
from ..base.types import warp_types
from ..kernels import kernel_functions
from ..neighbours.gather import gather_kernel, pair_geometry
from .context import context_func, correction_columns, inputs_for, mirror_matrix, odd_image, particle_inputs_struct
from .rowsum_kernels import flux_owner
from .spec import operator_info


def moment_regularisation(mu) -> float:
    """The first-moment correction's regularisation, checked: a positive number (InputError otherwise)."""
    if not float(mu) > 0.0:
        raise InputError(f"moment_mu must be positive (got {mu!r}): it regularises the first-moment correction "
                         f"(consistent_linear), whose exact system is singular and, on irregular sets, infeasible; "
                         f"the default is 1e-2")
    return float(mu)


def first_moment_kernel(operator: str, kernel: str, dim: int, periodic: tuple, dtype: str, ordered: bool):
    """See :func:`_first_moment_kernel` (keyed by the flux pair's owner, :func:`flux_owner`)."""
    return _first_moment_kernel(flux_owner(operator), kernel, dim, tuple(periodic), dtype, ordered)


@functools.cache
def first_moment_args(dtype: str):
    T, vec, mat = warp_types(dtype)

    @wp.struct
    class MomentArgs:
        w: wp.array(dtype=T)
        h: wp.array(dtype=T)
        grad_h: wp.array(dtype=vec)
        B: wp.array(dtype=mat)
        q: wp.array(dtype=vec)  # the current correction: n vectors q, then the columns of Q (n per column)
        n: int
        rows: int
        surface_threshold: T
        mu: T  # the regularisation (0: the plain residual, what moment_residual reads)
        rhs: wp.array(dtype=vec)  # 4 n: -W R(y) - mu D y on solved rows, 0 on free rows
        diag: wp.array(dtype=T)  # 4 n: (1 + mu) D (1 where D vanishes and on free rows)
        mask: wp.array(dtype=wp.int32)

    return MomentArgs


@functools.cache
def _first_moment_kernel(operator: str, kernel: str, dim: int, periodic: tuple, dtype: str, ordered: bool):
    """Stage 1's system at the current (q, Q): per particle the row sum b_i = sum_j w_j A_ij, the first moments
    M_i = sum_j w_j A_ij x_ji^T, the diagonal of K (w_i sum_j w_j psi_ij for q, w_i sum_j w_j psi_ij x_ji,c^2 for
    column c of Q) and the Shepard test; writes rhs = -w_i (b_i, M_i - I) - mu D y and diag = (1 + mu) D."""
    spec = operator_info(operator)
    T, vec, mat = warp_types(dtype)
    context = context_func(operator, kernel, dim, dtype)
    inputs = inputs_for(spec, dtype)
    kf = kernel_functions(kernel, dim, dtype)
    flux = spec.flux_pair
    Args = first_moment_args(dtype)
    D = int(dim)

    @wp.struct
    class Acc:
        inputs: particle_inputs_struct(dtype)
        b: vec
        M: mat
        d: T
        e: vec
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
        xji = -p.x_ij
        s.b = s.b + wj * A
        s.M = s.M + wj * wp.outer(A, xji)
        s.d = s.d + wj * c.psi_ij
        s.e = s.e + (wj * c.psi_ij) * wp.cw_mul(xji, xji)
        s.shepard = s.shepard + wj * kf.W(p.r, p.h_i)
        return s

    @wp.func
    def finish(a: Args, i: int, s: Acc):
        wi = a.w[i]
        if i < a.rows and s.shepard >= a.surface_threshold and s.d > T(0.0):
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
            a.mask[i] = 1
        else:
            a.rhs[i] = vec()
            a.diag[i] = T(1.0)
            for c in range(3):
                a.rhs[(c + 1) * a.n + i] = vec()
                a.diag[(c + 1) * a.n + i] = T(1.0)
            a.mask[i] = 0

    return gather_kernel(f"moment_system_{operator}", dtype, periodic, ordered, Args, init, pair, finish)


@functools.cache
def moment_matvec_args(dtype: str):
    T, vec, _ = warp_types(dtype)

    @wp.struct
    class MomentMatvecArgs:
        w: wp.array(dtype=T)
        mask: wp.array(dtype=wp.int32)
        x: wp.array(dtype=vec)  # 4 n
        out: wp.array(dtype=vec)  # 4 n
        diag: wp.array(dtype=T)  # (1 + mu) D
        mu_frac: T  # mu / (1 + mu): the regularisation term is mu_frac diag x
        n: int
        rows: int
        mother: wp.array(dtype=wp.int32)
        reflect: int

    return MomentMatvecArgs


@functools.cache
def moment_matvec_kernel(kernel: str, dim: int, periodic: tuple, dtype: str, ordered: bool):
    """out = (K + mu D) x over the (q, Q) unknowns: with dA_ij = psi_ij [x_i - x_j + (X_i + X_j) x_ji], the rows
    w_i sum_j w_j dA_ij and the moments w_i sum_j w_j dA_ij x_ji^T (column by column) on solved rows, x on free
    rows. Free neighbours' unknowns are 0; a ghost j >= rows with reflect takes its mother's, mirrored (q: first
    component flipped; Q: S Q S with S = diag(-1, 1, 1)), as the row-sum matvec does."""
    T, vec, mat = warp_types(dtype)
    kf = kernel_functions(kernel, dim, dtype)
    Args = moment_matvec_args(dtype)

    @wp.struct
    class Acc:
        xi: vec
        Xi: mat
        s: vec
        M: mat

    @wp.func
    def init(a: Args, i: int):
        s = Acc()
        s.xi = a.x[i]
        s.Xi = correction_columns(a.x, a.n, i)
        return s

    @wp.func
    def pair(a: Args, p: pair_geometry(dtype), s: Acc):
        psi = -kf.dWdr(p.r, wp.max(p.h_i, p.h_j))
        xj = vec()
        Xj = mat()
        if p.j >= a.rows:
            if a.reflect != 0:
                m = a.mother[p.j - a.rows]
                if a.mask[m] != 0:
                    xj = odd_image(a.x[m])
                    Xj = mirror_matrix(correction_columns(a.x, a.n, m))
        elif a.mask[p.j] != 0:
            xj = a.x[p.j]
            Xj = correction_columns(a.x, a.n, p.j)
        xji = -p.x_ij
        dA = psi * (s.xi - xj + (s.Xi + Xj) * xji)
        wj = a.w[p.j]
        s.s = s.s + wj * dA
        s.M = s.M + wj * wp.outer(dA, xji)
        return s

    @wp.func
    def finish(a: Args, i: int, s: Acc):
        if a.mask[i] != 0:
            wi = a.w[i]
            a.out[i] = wi * s.s + (a.mu_frac * a.diag[i]) * s.xi
            R = wp.transpose(s.M)
            for c in range(3):
                a.out[(c + 1) * a.n + i] = wi * R[c] + (a.mu_frac * a.diag[(c + 1) * a.n + i]) * a.x[(c + 1) * a.n + i]
        else:
            a.out[i] = s.xi
            for c in range(3):
                a.out[(c + 1) * a.n + i] = a.x[(c + 1) * a.n + i]

    return gather_kernel("moment_matvec", dtype, periodic, ordered, Args, init, pair, finish)
