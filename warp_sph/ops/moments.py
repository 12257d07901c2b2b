# NOTE: no `from __future__ import annotations` here: Warp must evaluate kernel annotations.
"""The particle moments of normalised Laplacians: one gather pass before the Laplacian.

Scalar (trace) moments n_i = sum_j w_j lambda_ij r_ij^2 / (2 d), and the tensor records of the "tensor" and
"consistent" normalisations (a small system per particle; a particle where it is singular or not positive definite
enough falls back to the trace normalisation and its record's ``fallback`` is 1). docs/theory.md §2.8."""

import functools
from typing import Any

import warp as wp

from ..base.errors import InputError
from ..base.types import warp_types
from ..neighbours.gather import gather_kernel
from .spec import TENSOR_MIN_EIGENVALUE, laplacian_info
from .weights import raw_weight_func, tensor_moment


def moment_array(name: str, n: int, dtype: str, device):
    """A particle-moment array of n entries for a Laplacian (ones, or the identity record: the weights of an
    unfilled array are the unnormalised ones)."""
    T, _, _ = warp_types(dtype)
    if not laplacian_info(name).tensor:
        return wp.ones(n, dtype=T, device=device)
    arr = wp.zeros(n, dtype=tensor_moment(dtype), device=device)
    wp.launch(_identity_moment_kernel(dtype), dim=n, inputs=[arr], device=device)
    return arr


@functools.cache
def _identity_moment_kernel(dtype: str):
    T, vec, mat = warp_types(dtype)
    M = tensor_moment(dtype)

    @wp.kernel(enable_backward=False, module="unique")
    def identity_moment(a: wp.array(dtype=M)):
        i = wp.tid()
        r = M()
        r.A = wp.identity(n=3, dtype=T)
        r.n = T(1.0)
        a[i] = r

    return identity_moment


@functools.cache
def moment_args(dtype: str, tensor: bool = False):
    """The Warp struct of :func:`moment_kernel`'s arguments in `dtype` (cached): volumes ``w`` and the output
    ``n``, the particle moments (scalars, or with `tensor` the solved :func:`tensor_moment` records)."""
    T, vec, _ = warp_types(dtype)
    M = tensor_moment(dtype) if tensor else T

    @wp.struct
    class MomentArgs:
        w: wp.array(dtype=T)
        n: wp.array(dtype=M)

    return MomentArgs


def moment_kernel(name: str, kernel: str, dim: int, periodic: tuple, dtype: str, ordered: bool = False,
                  differentiable: bool = False):
    """The particle-moment pass of a Laplacian: the scalar n_i or, for a tensor normalisation, the
    solved record (:func:`tensor_moment`). Its arguments are ``moment_args(dtype,
    laplacian_info(name).tensor)``. differentiable: the backward-enabled scalar pass (a plain sum); the tensor
    passes have none (their pivoted elimination stores into matrix components, which Warp's adjoint drops)."""
    spec = laplacian_info(name)
    if spec.tensor:
        if differentiable:
            raise InputError(f"laplacian {name!r}: its tensor moment pass is not differentiable; use "
                             f"'morris_normalised' or 'morris' for a differentiated run")
        return tensor_moment_kernel(name, kernel, dim, periodic, dtype, ordered)
    return scalar_moment_kernel(name, kernel, dim, periodic, dtype, ordered, differentiable)


@functools.cache
def scalar_moment_kernel(name: str, kernel: str, dim: int, periodic: tuple, dtype: str, ordered: bool = False,
                         differentiable: bool = False):
    """n_i = sum_j w_j lambda_ij r_ij^2 / (2 d) of a normalised Laplacian (the unnormalised weight)."""
    T, vec, _ = warp_types(dtype)
    Args = moment_args(dtype)
    raw = raw_weight_func(name, kernel, dim, dtype)
    inv = 1.0 / (2.0 * dim)

    @wp.func
    def init_(a: Args, i: int):
        return T(0.0)

    @wp.func
    def pair_(a: Args, q: Any, s: T):
        return s + a.w[q.j] * raw(q.x_ij, q.r2, q.r, q.h_i, q.h_j) * q.r2

    @wp.func
    def finish_(a: Args, i: int, s: T):
        a.n[i] = s * T(inv)

    return gather_kernel(f"laplacian_moment_{name}", dtype, periodic, ordered, Args, init_, pair_, finish_,
                         differentiable=differentiable)


#: the Voigt pairs (a, b) of a symmetric d x d tensor: the diagonal first, then a < b
VOIGT = {1: ((0, 0),), 2: ((0, 0), (1, 1), (0, 1)), 3: ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))}


@functools.cache
def _voigt_funcs(dim: int, dtype: str, consistent: bool):
    """The basis of the tensor moment systems, e = x / r:
    phi(e) = (e_a e_b (2 off the diagonal)) over the Voigt pairs, so that e^T A e = c . phi;
    psi(e) = (phi, -e) for "consistent" (its weight is lambda (e^T A e + b . e_ji) with e_ji = -e);
    rho(e, s) = (s^2 phi / 2, -s e) with s = r / h: the conditions sum_j w_j lambda~ h^2 rho = (1_d, 0, 0_d)."""
    T, vec, mat = warp_types(dtype)
    pairs = VOIGT[dim]
    P = len(pairs)
    K = P + (dim if consistent else 0)
    VK = wp.types.vector(length=K, dtype=T)
    MK = wp.types.matrix(shape=(K, K), dtype=T)
    ia = wp.constant(wp.types.vector(length=P, dtype=wp.int32)(*[a for a, _ in pairs]))
    ib = wp.constant(wp.types.vector(length=P, dtype=wp.int32)(*[b for _, b in pairs]))

    @wp.func
    def psi(e: vec):
        out = VK()
        for k in range(wp.static(P)):
            f = e[ia[k]] * e[ib[k]]
            if k >= wp.static(dim):
                f = T(2.0) * f
            out[k] = f
        if wp.static(consistent):
            for c in range(wp.static(dim)):
                out[wp.static(P) + c] = -e[c]
        return out

    @wp.func
    def rho(e: vec, s: T):
        out = psi(e)
        for k in range(wp.static(P)):
            out[k] = T(0.5) * s * s * out[k]
        if wp.static(consistent):
            for c in range(wp.static(dim)):
                out[wp.static(P) + c] = s * out[wp.static(P) + c]
        return out

    @wp.func
    def target():
        t = VK()
        for c in range(wp.static(dim)):
            t[c] = T(1.0)
        return t

    @wp.func
    def solve(G: MK, b: VK, tol: T):
        """Gaussian elimination with partial pivoting; ok = False where a pivot is below tol * max |G|."""
        scale = T(0.0)
        for r in range(wp.static(K)):
            for c in range(wp.static(K)):
                scale = wp.max(scale, wp.abs(G[r, c]))
        ok = scale > T(0.0)
        for k in range(wp.static(K)):
            p = k
            best = wp.abs(G[k, k])
            for r in range(k + 1, wp.static(K)):
                if wp.abs(G[r, k]) > best:
                    best = wp.abs(G[r, k])
                    p = r
            if best <= tol * scale:
                ok = False
                best = scale  # keep going on a harmless pivot: the result is discarded
                G[k, k] = scale
                p = k
            if p != k:
                for c in range(wp.static(K)):
                    t = G[k, c]
                    G[k, c] = G[p, c]
                    G[p, c] = t
                tb = b[k]
                b[k] = b[p]
                b[p] = tb
            for r in range(k + 1, wp.static(K)):
                f = G[r, k] / G[k, k]
                for c in range(k, wp.static(K)):
                    G[r, c] = G[r, c] - f * G[k, c]
                b[r] = b[r] - f * b[k]
        x = VK()
        for kk in range(wp.static(K)):
            k = wp.static(K) - 1 - kk
            acc = b[k]
            for c in range(k + 1, wp.static(K)):
                acc = acc - G[k, c] * x[c]
            x[k] = acc / G[k, k]
        return x, ok

    @wp.func
    def unpack(c: VK):
        A = mat()
        for k in range(wp.static(P)):
            A[ia[k], ib[k]] = c[k]
            A[ib[k], ia[k]] = c[k]
        b = vec()
        if wp.static(consistent):
            for d in range(wp.static(dim)):
                b[d] = c[wp.static(P) + d]
        return A, b

    return psi, rho, target, solve, unpack, VK, MK


@functools.cache
def tensor_moment_kernel(name: str, kernel: str, dim: int, periodic: tuple, dtype: str, ordered: bool = False):
    """The record of a tensor-normalised Laplacian per particle: one gather pass accumulates
    G_i = sum_j w_j lambda_ij h_i^2 rho(e_ij, r/h_i) psi(e_ij)^T (K x K) and n_i, and solves G_i c_i = target
    (module docstring; the fallback where the system is singular or, for "tensor", A_i not positive definite)."""
    T, vec, mat = warp_types(dtype)
    spec = laplacian_info(name)
    consistent = spec.normalisation == "consistent"
    Args = moment_args(dtype, True)
    M = tensor_moment(dtype)
    raw = raw_weight_func(name, kernel, dim, dtype)
    psi, rho, target, solve, unpack, VK, MK = _voigt_funcs(dim, dtype, consistent)
    inv = 1.0 / (2.0 * dim)
    tol = 1e-10 if dtype == "float64" else 1e-5
    check_positive = not consistent
    lam_min = TENSOR_MIN_EIGENVALUE

    @wp.struct
    class Acc:
        G: MK
        n: T

    @wp.func
    def init_(a: Args, i: int):
        s = Acc()
        return s

    @wp.func
    def pair_(a: Args, q: Any, s: Acc):
        if q.r2 > T(0.0):
            wl = a.w[q.j] * raw(q.x_ij, q.r2, q.r, q.h_i, q.h_j)
            e = q.x_ij / q.r
            s.G = s.G + (wl * q.h_i * q.h_i) * wp.outer(rho(e, q.r / q.h_i), psi(e))
            s.n = s.n + wl * q.r2
        return s

    @wp.func
    def finish_(a: Args, i: int, s: Acc):
        out = M()
        out.n = s.n * T(inv)
        c, ok = solve(s.G, target(), T(tol))
        A, b = unpack(c)
        if wp.static(check_positive):
            if ok:
                # the smallest eigenvalue of A (padded beyond the dimension with its mean diagonal)
                Ap = A
                md = T(0.0)
                for d in range(wp.static(dim)):
                    md = md + A[d, d]
                md = md / T(dim)
                for d in range(wp.static(dim), 3):
                    Ap[d, d] = md
                Q, ev = wp.eig3(Ap)
                ok = wp.min(ev[0], wp.min(ev[1], ev[2])) * out.n >= T(lam_min)
        if ok and out.n > T(0.0):
            out.A = A
            out.b = b
        else:
            out.fallback = 1
            inv_n = T(0.0)
            if out.n > T(0.0):
                inv_n = T(1.0) / out.n
            for d in range(wp.static(dim)):
                out.A[d, d] = inv_n
        a.n[i] = out

    return gather_kernel(f"laplacian_tensor_moment_{name}", dtype, periodic, ordered, Args, init_, pair_, finish_)
