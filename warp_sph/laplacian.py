# NOTE: no `from __future__ import annotations` here: Warp must evaluate kernel annotations.
"""Laplacian operators: the registry, the plugin contract, the pass builders and a numpy-in / numpy-out evaluation.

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
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import warp as wp

from .config import init, numpy_dtype, resolve_device, resolve_dtype
from .errors import InputError
from .gather import gather_kernel
from .kernels import get_kernel, kernel_functions
from .neighbours import NeighbourGrid
from .particles import Particles
from .registry import Registry, context_reads
from .types import warp_types

#: the fields of the pair geometry a Laplacian's pair weight may read
LAPLACIAN_FIELDS = ("x_ij", "r", "r2", "h_ij", "dWdr_r")

#: how a normalised Laplacian's weight is corrected per particle (module docstring, docs/theory.md §2.8)
NORMALISATIONS = {
    "trace": "lambda_ij 2 / (n_i + n_j), n_i = sum_j w_j lambda_ij r_ij^2 / (2 d)",
    "tensor": "lambda_ij e^T (A_i + A_j)/2 e, "
              "sum_j w_j lambda_ij r^2 (e^T A_i e)(e^T H e)/2 = tr H for all symmetric H",
    "consistent": "lambda_ij (e^T A_i e + b_i . e_ji), sum_j w_j lambda~_ij x_ji = 0, "
                  "sum_j w_j lambda~_ij x_ji x_ji^T / 2 = I",
}

#: the "tensor" normalisation falls back to the trace one where lambda_min(A_i) n_i is below this (A_i = I / n_i on a
#: lattice-symmetric support, so this is the smallest eigenvalue relative to the isotropic one)
TENSOR_MIN_EIGENVALUE = 0.25


@dataclass(frozen=True)
class LaplacianSpec:
    """A Laplacian operator: its pair weight and what it guarantees.

    ``pair`` is a ``wp.func`` (q) -> scalar, the weight lambda_ij >= 0 of L(f)_i = sum_j w_j lambda_ij (f_j - f_i);
    it must be symmetric in i, j when ``symmetric`` is declared (verify checks it). ``normalised``: the factory
    corrects lambda_ij by the particle moments, as ``normalisation`` says (:data:`NORMALISATIONS`; "trace": divides
    it by (n_i + n_j)/2). ``exact_quadratic_lattice``: L(x_a^2) = 2 on a lattice with a full support (the property
    that removes the fixed-h/dx bias); ``exact_quadratic``: L(q) = tr Hess q for every quadratic q on any set where
    the moment system is well-posed (only the row-wise "consistent" normalisation can: a symmetric scalar pair weight
    cannot impose the second-moment tensor row by row)."""

    name: str
    pair: object
    summary: str
    formula: str
    symmetric: bool
    exact_quadratic_lattice: bool
    normalised: bool = False
    reference: str = ""
    extra: dict = field(default_factory=dict, compare=False)
    normalisation: str = "trace"
    exact_quadratic: bool = False

    def __post_init__(self):
        if not self.name or not self.name.replace("_", "").isalnum():
            raise InputError(f"laplacian name {self.name!r} must be a non-empty identifier")
        if self.normalisation not in NORMALISATIONS:
            raise InputError(f"laplacian {self.name!r}: normalisation {self.normalisation!r} is not one of "
                             f"{', '.join(NORMALISATIONS)}")
        if self.normalisation != "trace" and not self.normalised:
            raise InputError(f"laplacian {self.name!r}: normalisation {self.normalisation!r} needs normalised=True")
        if self.symmetric and self.normalised and self.normalisation == "consistent":
            raise InputError(f"laplacian {self.name!r}: the consistent normalisation is row-wise (not symmetric)")
        reads = context_reads(self.pair, 0)
        if reads is not None:
            unknown = sorted(reads - set(LAPLACIAN_FIELDS))
            if unknown:
                raise InputError(f"laplacian {self.name!r}: its pair weight reads "
                                 f"{', '.join('q.' + u for u in unknown)}, which the pair geometry does not have "
                                 f"(fields: {', '.join(LAPLACIAN_FIELDS)})")

    @property
    def tensor(self) -> bool:
        """Whether its particle moments are a :func:`tensor_moment` record (else one scalar n_i)."""
        return self.normalised and self.normalisation != "trace"

    def properties(self) -> dict:
        return {"symmetric": self.symmetric, "conservative": self.symmetric,
                "exact_quadratic_lattice": self.exact_quadratic_lattice, "exact_quadratic": self.exact_quadratic,
                "normalised": self.normalised, "normalisation": self.normalisation if self.normalised else None}


LAPLACIANS = Registry("laplacian", "warp_sph.laplacians", LaplacianSpec)


def register_laplacian(spec: LaplacianSpec, source: str = "runtime") -> LaplacianSpec:
    return LAPLACIANS.add(spec, source)


def laplacian_names() -> list:
    """Names of every registered Laplacian."""
    return LAPLACIANS.names()


def laplacian_info(name: str) -> LaplacianSpec:
    return LAPLACIANS.get(name)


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


# ------------------------------------------------------------------------------------------------ passes


@functools.cache
def moment_args(dtype: str, tensor: bool = False):
    T, vec, _ = warp_types(dtype)
    M = tensor_moment(dtype) if tensor else T

    @wp.struct
    class MomentArgs:
        w: wp.array(dtype=T)
        n: wp.array(dtype=M)

    return MomentArgs


def moment_kernel(name: str, kernel: str, dim: int, periodic: tuple, dtype: str, ordered: bool = False,
                  differentiable: bool = False):
    """The particle-moment pass of a Laplacian: the scalar n_i (:func:`scalar_moment_kernel`) or, for a tensor
    normalisation, the solved record (:func:`tensor_moment_kernel`). Its arguments are ``moment_args(dtype,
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


# ------------------------------------------------------------------------------------------------ evaluation


def laplacian(particles: Particles, values, operator: str = "morris_normalised", kernel: str = "wendland_c2",
              dtype="float64", device=None, return_moment: bool = False, return_fallback: bool = False):
    """L(f) of a scalar (N,) or vector (N, d) field on a particle set, numpy in / numpy out (float64 arrays).

    return_moment: also return the particle moments n_i (1 in the continuum limit; the quadrature factor by which
    the unnormalised sum misses |x|^2); return_fallback: also return the mask of the particles where a tensor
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
