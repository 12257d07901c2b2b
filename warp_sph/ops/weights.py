# NOTE: no `from __future__ import annotations` here: Warp must evaluate kernel annotations.
"""The Laplacians' pair weights: the geometry a weight reads and the normalised weight of one pair.

:func:`laplacian_context` is the struct a Laplacian plugin's ``pair(q)`` receives; :func:`weight_func` gives the
weight lambda_ij a scheme's pair loop uses, with the plugin's normalisation (none, trace, tensor or consistent;
:mod:`warp_sph.ops.moments` computes the particle records it reads)."""

import functools

import warp as wp

from ..base.types import warp_types
from ..kernels import kernel_functions
from .spec import laplacian_info


@functools.cache
def laplacian_context(dtype: str):
    """The pair geometry a Laplacian's pair weight reads."""
    T, vec, _ = warp_types(dtype)

    @wp.struct
    class LaplacianContext:
        x_ij: vec
        r: T
        r2: T
        h_ij: T
        dWdr_r: T

    return LaplacianContext


@functools.cache
def tensor_moment(dtype: str):
    """The per-particle record of a tensor-normalised Laplacian: A (symmetric; zero rows beyond the dimension), b
    (the "consistent" first-moment correction; zero for "tensor"), n (the trace moment, as for "trace") and
    fallback (1 where the trace normalisation A = I / n, b = 0 replaced the solved one)."""
    T, vec, mat = warp_types(dtype)

    @wp.struct
    class TensorMoment:
        A: mat
        b: vec
        n: T
        fallback: int

    return TensorMoment


def moment_type(name: str, dtype: str):
    """The element type of a Laplacian's particle-moment array: a scalar, or a :func:`tensor_moment` record."""
    T, _, _ = warp_types(dtype)
    return tensor_moment(dtype) if laplacian_info(name).tensor else T


@functools.cache
def raw_weight_func(name: str, kernel: str, dim: int, dtype: str):
    """wp.func (x_ij, r2, r, h_i, h_j) -> the plugin's unnormalised pair weight lambda_ij."""
    T, vec, _ = warp_types(dtype)
    kf = kernel_functions(kernel, dim, dtype)
    Ctx = laplacian_context(dtype)
    pair = laplacian_info(name).pair

    @wp.func
    def raw_weight(x_ij: vec, r2: T, r: T, h_i: T, h_j: T):
        q = Ctx()
        q.x_ij = x_ij
        q.r = r
        q.r2 = r2
        q.h_ij = T(0.5) * (h_i + h_j)
        q.dWdr_r = kf.dWdr_r(r, q.h_ij)
        return pair(q)

    return raw_weight


def _weight_trace(raw, T, vec, M, normalised):
    @wp.func
    def weight(x_ij: vec, r2: T, r: T, h_i: T, h_j: T, n_i: T, n_j: T):
        lam = raw(x_ij, r2, r, h_i, h_j)
        if wp.static(normalised):
            lam = lam * T(2.0) / (n_i + n_j)
        return lam

    return weight


def _weight_tensor(raw, T, vec, M, normalised):
    @wp.func
    def weight(x_ij: vec, r2: T, r: T, h_i: T, h_j: T, n_i: M, n_j: M):
        # e^T (A_i + A_j)/2 e with e = x_ij / r (the quadratic form is even: the direction's sign does not matter)
        return raw(x_ij, r2, r, h_i, h_j) * T(0.5) * wp.dot(x_ij, (n_i.A + n_j.A) * x_ij) / r2

    return weight


def _weight_consistent(raw, T, vec, M, normalised):
    @wp.func
    def weight(x_ij: vec, r2: T, r: T, h_i: T, h_j: T, n_i: M, n_j: M):
        # row-wise: e^T A_i e + b_i . e_ji, e_ji = -x_ij / r (n_j is not read)
        return raw(x_ij, r2, r, h_i, h_j) * (wp.dot(x_ij, n_i.A * x_ij) / r2 - wp.dot(n_i.b, x_ij) / r)

    return weight


_WEIGHTS = {"trace": _weight_trace, "tensor": _weight_tensor, "consistent": _weight_consistent}


@functools.cache
def weight_func(name: str, kernel: str, dim: int, dtype: str):
    """wp.func (x_ij, r2, r, h_i, h_j, n_i, n_j) -> lambda_ij of one Laplacian, the normalisation included: n_i, n_j
    are the particle moments of :func:`moment_type` (unnormalised Laplacians ignore them: pass anything)."""
    T, vec, _ = warp_types(dtype)
    spec = laplacian_info(name)
    raw = raw_weight_func(name, kernel, dim, dtype)
    return _WEIGHTS[spec.normalisation](raw, T, vec, moment_type(name, dtype), spec.normalised)
