# NOTE: no `from __future__ import annotations` here: Warp must evaluate kernel annotations.
"""Laplacian operators: the pass builder and a numpy-in / numpy-out evaluation (the contract: :mod:`.spec`).

A Laplacian plugin (:class:`LaplacianSpec`) gives one ``wp.func`` pair weight ``pair(q)`` of the pair geometry
``q`` (a :func:`laplacian_context` struct: x_ij, r, r2, h_ij = (h_i + h_j)/2, dWdr_r = (1/r) dW/dr(r, h_ij), the
kernel gradient g_ij = dWdr_r x_ij), a weight lambda_ij >= 0 with

    L(f)_i = sum_j w_j lambda_ij (f_j - f_i)

(docs/theory.md §2.8). Symmetric weights (lambda_ij = lambda_ji, which every plugin here has) make the operator
symmetric and conservative: sum_i w_i L(f)_i = 0 and <L f, g>_h = <f, L g>_h on a closed set, and, with
lambda_ij >= 0, negative semi-definite (a viscous term built on it only dissipates energy).

``normalised`` plugins divide the weight by the pair mean of the particle moments

    n_i = sum_j w_j lambda_ij r_ij^2 / (2 d)          (n_i = 1 in the continuum limit)

computed by one gather pass before the Laplacian (:func:`moment_kernel`): L(|x|^2) = 2 d then holds exactly where
n_i = n_j, and on a lattice-symmetric support L(x_a^2) = 2 exactly for every axis, which removes the quadrature
bias of the unnormalised sum at a fixed h/dx (Morris: L(x^2) = 1.925 on the 2-D lattice at h = 1.3 dx).

The trace normalisation is exact for x_a^2 only where the support has the lattice's symmetry. Two tensor
normalisations (``normalisation``) solve a small system per particle instead (:func:`tensor_moment_kernel`; the
per-particle record is a :func:`tensor_moment` struct, the scalar n_i stays in it):

    "tensor"      lambda~_ij = lambda_ij e_ij^T (A_i + A_j)/2 e_ij, A_i symmetric from
                  sum_j w_j lambda_ij r_ij^2 (e^T A_i e)(e^T H e)/2 = tr H for every symmetric H
                  (d(d+1)/2 unknowns: 3 in 2-D, 6 in 3-D); the pair mean keeps it symmetric, conservative and, with
                  A_i positive definite, dissipative; exact for quadratics where neighbouring particles see the
                  same neighbourhood (every lattice, sheared ones included), not on disordered sets
    "consistent"  lambda~_ij = lambda_ij (e_ij^T A_i e_ij + b_i . e_ji), (A_i, b_i) from
                  sum_j w_j lambda~_ij x_ji = 0 and sum_j w_j lambda~_ij x_ji x_ji^T / 2 = I
                  (d(d+3)/2 unknowns: 5 in 2-D, 9 in 3-D): exact for every quadratic on any set where the system
                  is well-posed, truncated supports included; row-wise, so neither symmetric nor conservative

Where the system is singular (fewer directions than unknowns) or, for "tensor", A_i is not positive definite
enough (lambda_min(A_i) n_i < TENSOR_MIN_EIGENVALUE), the particle falls back to the trace normalisation
A_i = I / n_i, b_i = 0 and its record's ``fallback`` is 1 (:func:`laplacian` returns the mask on request).

Plugins register through the entry-point group ``warp_sph.laplacians`` (built-ins included), like gradient
operators; schemes pick them by name for a slot whose kind is "laplacian".
"""

import functools
from typing import Any

import numpy as np
import warp as wp

from ..base.config import init, numpy_dtype, resolve_device, resolve_dtype
from ..base.errors import InputError
from ..base.types import warp_types
from ..kernels import get_kernel
from ..neighbours.gather import gather_kernel
from ..neighbours.nlist import NeighbourGrid
from ..particles import Particles
from .moments import moment_args, moment_array, moment_kernel
from .spec import laplacian_info
from .weights import moment_type, tensor_moment, weight_func


@functools.cache
def laplacian_args(dtype: str, components: int, tensor: bool = False):
    T, vec, _ = warp_types(dtype)
    F = T if components == 1 else vec
    M = tensor_moment(dtype) if tensor else T

    @wp.struct
    class LaplacianArgs:
        w: wp.array(dtype=T)
        n: wp.array(dtype=M)
        f: wp.array(dtype=F)
        out: wp.array(dtype=F)

    return LaplacianArgs


@functools.cache
def laplacian_kernel(name: str, kernel: str, dim: int, periodic: tuple, dtype: str, components: int = 1,
                     ordered: bool = False):
    """L(f)_i = sum_j w_j lambda_ij (f_j - f_i) of a scalar (components = 1) or vector field."""
    T, vec, _ = warp_types(dtype)
    tensor = laplacian_info(name).tensor
    Args = laplacian_args(dtype, components, tensor)
    weight = weight_func(name, kernel, dim, dtype)
    F = T if components == 1 else vec
    M = moment_type(name, dtype)

    @wp.struct
    class Acc:
        f: F
        n: M
        s: F

    @wp.func
    def init_(a: Args, i: int):
        acc = Acc()
        acc.f = a.f[i]
        acc.n = a.n[i]
        return acc

    @wp.func
    def pair_(a: Args, q: Any, acc: Acc):
        lam = weight(q.x_ij, q.r2, q.r, q.h_i, q.h_j, acc.n, a.n[q.j])
        acc.s = acc.s + (a.w[q.j] * lam) * (a.f[q.j] - acc.f)
        return acc

    @wp.func
    def finish_(a: Args, i: int, acc: Acc):
        a.out[i] = acc.s

    return gather_kernel(f"laplacian_{name}_{components}", dtype, periodic, ordered, Args, init_, pair_, finish_)


def laplacian(particles: Particles, values, operator: str = "morris_normalised", kernel: str = "wendland_c2",
              dtype="float64", device=None, return_moment: bool = False, return_fallback: bool = False):
    """L(f) of a scalar (N,) or vector (N, d) field on a particle set, numpy in / numpy out (float64 arrays).

    return_moment: also return the particle moments n_i (1 in the continuum limit; the quadrature factor by which
    the unnormalised sum misses ``|x|^2``); return_fallback: also return the mask of the particles where a tensor
    normalisation fell back to the trace one (all False for the others)."""
    if not isinstance(particles, Particles):
        raise InputError("particles must be a warp_sph.Particles (build one with warp_sph.Particles(...) or a "
                         "generator such as warp_sph.lattice)")
    spec = laplacian_info(operator)
    kname = get_kernel(kernel).name
    dtype = resolve_dtype(dtype)
    device = resolve_device(device)
    init()
    f = np.asarray(values, dtype=np.float64)
    n, dim = particles.n, particles.dim
    if f.shape not in ((n,), (n, dim)):
        raise InputError(f"values must have shape ({n},) or ({n}, {dim}), got {f.shape}")
    components = 1 if f.ndim == 1 else 3
    T, vec, _ = warp_types(dtype)
    npd = numpy_dtype(dtype)

    def pad(a):
        out = np.zeros((a.shape[0], 3), dtype=npd)
        out[:, : a.shape[1]] = a
        return out

    x = wp.array(pad(particles.positions), dtype=vec, device=device)
    w = wp.array(particles.volumes.astype(npd), dtype=T, device=device)
    h = wp.array(particles.h.astype(npd), dtype=T, device=device)
    support = get_kernel(kname).support
    grid = NeighbourGrid(x, dim, support * float(particles.h.max()), support, particles.box,
                         tuple(particles.periodic), dtype, device)
    grid.build(x)
    periodic = tuple(particles.periodic)
    nm = moment_array(operator, n, dtype, device)
    if spec.normalised or return_moment:
        ma = moment_args(dtype, spec.tensor)()
        ma.w, ma.n = w, nm
        moment_kernel(operator, kname, dim, periodic, dtype).launch(grid, x, h, ma)
    la = laplacian_args(dtype, components, spec.tensor)()
    la.w, la.n = w, nm
    if components == 1:
        la.f = wp.array(f.astype(npd), dtype=T, device=device)
        la.out = wp.zeros(n, dtype=T, device=device)
    else:
        la.f = wp.array(pad(f), dtype=vec, device=device)
        la.out = wp.zeros(n, dtype=vec, device=device)
    laplacian_kernel(operator, kname, dim, periodic, dtype, components).launch(grid, x, h, la)
    out = la.out.numpy().astype(np.float64)
    out = out if components == 1 else out[:, :dim]
    rec = nm.numpy()
    extra = []
    if return_moment:
        extra.append((rec["n"] if spec.tensor else rec).astype(np.float64))
    if return_fallback:
        extra.append(rec["fallback"] != 0 if spec.tensor else np.zeros(n, bool))
    return (out, *extra) if extra else out
