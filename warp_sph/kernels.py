# NOTE: no `from __future__ import annotations` here: Warp must evaluate kernel annotations.
"""Smoothing kernels W(r, h) = sigma_d h^-d f(r/h) with support R h (docs/theory.md §1).

Each kernel gives the dimensionless shape f(q) and its derivative f'(q) as generic ``wp.func``s; the
factory :func:`kernel_functions` turns them into W, dW/dr and dW/dh for one (kernel, dimension,
dtype), with the normalisation folded in as a constant of that dtype. Registering a kernel compiles
nothing.
"""



import functools
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import warp as wp

from .base.config import init, numpy_dtype, resolve_device, warp_dtype
from .base.errors import InputError
from .base.registry import Registry


@dataclass(frozen=True)
class SmoothingKernel:
    """A radial smoothing kernel: shape functions per dimension, normalisation and support."""

    name: str
    support: float  # R: W vanishes for r >= R h
    sigma: dict  # dim -> sigma_d
    f: dict  # dim -> wp.func f(q)
    df: dict  # dim -> wp.func f'(q)
    inflection: dict  # dim -> q* where f'' = 0 (Swegle criterion, shifting normalisation)
    summary: str = ""
    #: dim -> wp.func F(q) = f'(q)/q, finite at q = 0, where the kernel has a closed form (Wendland: a
    #: polynomial), so that gradW = sigma h^-(d+2) F(q) x_ij costs no division by r; else f'(q)/q is used
    dfq: dict = field(default_factory=dict)
    reference: str = ""
    dims: tuple = field(default=(1, 2, 3))


# --------------------------------------------------------------------------------------------- shapes


@wp.func
def _cubic_f(q: Any):
    if q < type(q)(1.0):
        return type(q)(1.0) - type(q)(1.5) * q * q + type(q)(0.75) * q * q * q
    if q < type(q)(2.0):
        t = type(q)(2.0) - q
        return type(q)(0.25) * t * t * t
    return type(q)(0.0)


@wp.func
def _cubic_df(q: Any):
    if q < type(q)(1.0):
        return type(q)(-3.0) * q + type(q)(2.25) * q * q
    if q < type(q)(2.0):
        t = type(q)(2.0) - q
        return type(q)(-0.75) * t * t
    return type(q)(0.0)


@wp.func
def _pos(t: Any):
    return wp.max(t, type(t)(0.0))


@wp.func
def _quintic_f(q: Any):
    a = _pos(type(q)(3.0) - q)
    b = _pos(type(q)(2.0) - q)
    c = _pos(type(q)(1.0) - q)
    return a * a * a * a * a - type(q)(6.0) * b * b * b * b * b + type(q)(15.0) * c * c * c * c * c


@wp.func
def _quintic_df(q: Any):
    a = _pos(type(q)(3.0) - q)
    b = _pos(type(q)(2.0) - q)
    c = _pos(type(q)(1.0) - q)
    return type(q)(-5.0) * a * a * a * a + type(q)(30.0) * b * b * b * b - type(q)(75.0) * c * c * c * c


@wp.func
def _wc2_f(q: Any):
    t = _pos(type(q)(1.0) - type(q)(0.5) * q)
    return t * t * t * t * (type(q)(2.0) * q + type(q)(1.0))


@wp.func
def _wc2_df(q: Any):
    t = _pos(type(q)(1.0) - type(q)(0.5) * q)
    return type(q)(-5.0) * q * t * t * t


@wp.func
def _wc2_dfq(q: Any):
    t = _pos(type(q)(1.0) - type(q)(0.5) * q)
    return type(q)(-5.0) * t * t * t


@wp.func
def _cubic_dfq(q: Any):
    if q < type(q)(1.0):
        return type(q)(-3.0) + type(q)(2.25) * q
    if q < type(q)(2.0):
        t = type(q)(2.0) - q
        return type(q)(-0.75) * t * t / q
    return type(q)(0.0)


@wp.func
def _wc4_f(q: Any):
    t = _pos(type(q)(1.0) - type(q)(0.5) * q)
    t2 = t * t
    return t2 * t2 * t2 * ((type(q)(35.0) / type(q)(12.0)) * q * q + type(q)(3.0) * q + type(q)(1.0))


@wp.func
def _wc4_df(q: Any):
    t = _pos(type(q)(1.0) - type(q)(0.5) * q)
    t2 = t * t
    return (type(q)(-14.0) / type(q)(3.0)) * q * (type(q)(1.0) + type(q)(2.5) * q) * t2 * t2 * t


@wp.func
def _wc4_dfq(q: Any):
    t = _pos(type(q)(1.0) - type(q)(0.5) * q)
    t2 = t * t
    return (type(q)(-14.0) / type(q)(3.0)) * (type(q)(1.0) + type(q)(2.5) * q) * t2 * t2 * t


@wp.func
def _wc2_1d_f(q: Any):
    t = _pos(type(q)(1.0) - type(q)(0.5) * q)
    return t * t * t * (type(q)(1.5) * q + type(q)(1.0))


@wp.func
def _wc2_1d_df(q: Any):
    t = _pos(type(q)(1.0) - type(q)(0.5) * q)
    return type(q)(-3.0) * q * t * t


@wp.func
def _wc2_1d_dfq(q: Any):
    t = _pos(type(q)(1.0) - type(q)(0.5) * q)
    return type(q)(-3.0) * t * t


@wp.func
def _wc4_1d_f(q: Any):
    t = _pos(type(q)(1.0) - type(q)(0.5) * q)
    t2 = t * t
    return t2 * t2 * t * (type(q)(2.0) * q * q + type(q)(2.5) * q + type(q)(1.0))


@wp.func
def _wc4_1d_df(q: Any):
    t = _pos(type(q)(1.0) - type(q)(0.5) * q)
    t2 = t * t
    return type(q)(-3.5) * q * (type(q)(2.0) * q + type(q)(1.0)) * t2 * t2


@wp.func
def _wc4_1d_dfq(q: Any):
    t = _pos(type(q)(1.0) - type(q)(0.5) * q)
    t2 = t * t
    return type(q)(-3.5) * (type(q)(2.0) * q + type(q)(1.0)) * t2 * t2


_PI = np.pi

#: smoothing kernels: the built-in ones below, and those of the entry-point group ``warp_sph.kernels``
KERNELS = Registry("smoothing kernel", "warp_sph.kernels", SmoothingKernel)


def register_kernel(kernel: SmoothingKernel, source: str = "runtime") -> SmoothingKernel:
    """Add a smoothing kernel to the registry (names are unique)."""
    return KERNELS.add(kernel, source)


register_kernel(
    SmoothingKernel(
        "cubic", 2.0,
        sigma={1: 2.0 / 3.0, 2: 10.0 / (7.0 * _PI), 3: 1.0 / _PI},
        f={d: _cubic_f for d in (1, 2, 3)}, df={d: _cubic_df for d in (1, 2, 3)},
        inflection={d: 2.0 / 3.0 for d in (1, 2, 3)}, dfq={d: _cubic_dfq for d in (1, 2, 3)},
        summary="cubic B-spline M4, support 2h",
        reference="Monaghan & Lattanzio (1985)",
    ), "built-in"
)
register_kernel(
    SmoothingKernel(
        "quintic", 3.0,
        sigma={1: 1.0 / 120.0, 2: 7.0 / (478.0 * _PI), 3: 1.0 / (120.0 * _PI)},
        f={d: _quintic_f for d in (1, 2, 3)}, df={d: _quintic_df for d in (1, 2, 3)},
        inflection={d: 0.7593 for d in (1, 2, 3)},
        summary="quintic B-spline M6, support 3h",
        reference="Morris, Fox & Zhu (1997)",
    ), "built-in"
)
register_kernel(
    SmoothingKernel(
        "wendland_c2", 2.0,
        sigma={1: 5.0 / 8.0, 2: 7.0 / (4.0 * _PI), 3: 21.0 / (16.0 * _PI)},
        f={1: _wc2_1d_f, 2: _wc2_f, 3: _wc2_f}, df={1: _wc2_1d_df, 2: _wc2_df, 3: _wc2_df},
        inflection={1: 2.0 / 3.0, 2: 0.5, 3: 0.5}, dfq={1: _wc2_1d_dfq, 2: _wc2_dfq, 3: _wc2_dfq},
        summary="Wendland C2 (psi_3,1; psi_1,1 in 1-D), support 2h, no pairing instability",
        reference="Wendland (1995); Dehnen & Aly (2012)",
    ), "built-in"
)
register_kernel(
    SmoothingKernel(
        "wendland_c4", 2.0,
        sigma={1: 3.0 / 4.0, 2: 9.0 / (4.0 * _PI), 3: 495.0 / (256.0 * _PI)},
        f={1: _wc4_1d_f, 2: _wc4_f, 3: _wc4_f}, df={1: _wc4_1d_df, 2: _wc4_df, 3: _wc4_df},
        inflection={1: 0.5520, 2: 0.4711, 3: 0.4711}, dfq={1: _wc4_1d_dfq, 2: _wc4_dfq, 3: _wc4_dfq},
        summary="Wendland C4 (psi_3,2; psi_1,2 in 1-D), support 2h",
        reference="Wendland (1995); Dehnen & Aly (2012)",
    ), "built-in"
)


def kernel_names() -> list[str]:
    """Names of every registered smoothing kernel, sorted."""
    return KERNELS.names()


def get_kernel(name: str) -> SmoothingKernel:
    """The registered smoothing kernel of that name.

    Raises:
        InputError: no kernel has that name (the message suggests the closest registered ones).
    """
    return KERNELS.get(name)


def check_dim(dim) -> int:
    if dim not in (1, 2, 3):
        raise InputError(f"dimension must be 1, 2 or 3, got {dim!r}")
    return int(dim)


# ------------------------------------------------------------------------------------- W, dW/dr, dW/dh


@dataclass(frozen=True)
class KernelFunctions:
    """W(r,h), dW/dr(r,h), dW/dh(r,h), (1/r) dW/dr(r,h) and the support radius R, as wp.funcs of one dtype.

    One division per call (1/h); dWdr_r needs none by r where the kernel gives F(q) = f'(q)/q in closed form."""

    W: Any
    dWdr: Any
    dWdh: Any
    support: float
    dWdr_r: Any = None


@functools.cache
def kernel_functions(name: str, dim: int, dtype: str) -> KernelFunctions:
    """Build (memoised) the dimensional kernel functions for one (kernel, dim, dtype)."""
    K = get_kernel(name)
    dim = check_dim(dim)
    T = warp_dtype(dtype)
    f = K.f[dim]
    df = K.df[dim]
    sigma = T(K.sigma[dim])
    d = T(dim)
    closed = dim in K.dfq
    dfq = K.dfq.get(dim, df)
    tiny = T(1.0e-12)

    @wp.func
    def pow_d(inv: T):
        # inv^d with d fixed at build time (no pow)
        r = inv
        if wp.static(dim >= 2):
            r = r * inv
        if wp.static(dim >= 3):
            r = r * inv
        return r

    @wp.func
    def W(r: T, h: T):
        inv = T(1.0) / h
        return sigma * pow_d(inv) * f(r * inv)

    @wp.func
    def dWdr(r: T, h: T):
        inv = T(1.0) / h
        return sigma * pow_d(inv) * inv * df(r * inv)

    @wp.func
    def dWdh(r: T, h: T):
        inv = T(1.0) / h
        q = r * inv
        return -sigma * pow_d(inv) * inv * (d * f(q) + q * df(q))

    @wp.func
    def dWdr_r(r: T, h: T):
        # (1/r) dW/dr = sigma h^-(d+2) F(q); 0 at r = 0 where F has no closed form
        inv = T(1.0) / h
        q = r * inv
        F = T(0.0)
        if wp.static(closed):
            F = dfq(q)
        else:
            if q > tiny:
                F = df(q) / q
        return sigma * pow_d(inv) * inv * inv * F

    return KernelFunctions(W, dWdr, dWdh, K.support, dWdr_r)


@functools.cache
def _eval_kernel(name: str, dim: int, dtype: str):
    kf = kernel_functions(name, dim, dtype)
    T = warp_dtype(dtype)

    @wp.kernel(enable_backward=False, module="unique")
    def evaluate(r: wp.array(dtype=T), h: wp.array(dtype=T), out: wp.array2d(dtype=T)):
        i = wp.tid()
        out[i, 0] = kf.W(r[i], h[i])
        out[i, 1] = kf.dWdr(r[i], h[i])
        out[i, 2] = kf.dWdh(r[i], h[i])
        out[i, 3] = kf.dWdr_r(r[i], h[i])

    return evaluate


def evaluate_kernel(name: str, dim: int, r, h, dtype: str = "float64", device=None, over_r: bool = False):
    """Evaluate W, dW/dr and dW/dh at distances r (array) and smoothing lengths h (scalar or array).

    Returns three numpy arrays shaped like r (four with over_r: then also (1/r) dW/dr, the form the pair
    gradients use)."""
    init()
    get_kernel(name)
    dim = check_dim(dim)
    device = resolve_device(device)
    npt = numpy_dtype(dtype)
    r = np.asarray(r, dtype=np.float64)
    hb = np.broadcast_to(np.asarray(h, dtype=np.float64), r.shape)
    if np.any(~np.isfinite(r)) or np.any(r < 0):
        raise InputError("distances r must be finite and >= 0")
    if np.any(~(hb > 0)):
        raise InputError("smoothing lengths h must be > 0")
    rw = wp.array(r.ravel().astype(npt), dtype=warp_dtype(dtype), device=device)
    hw = wp.array(hb.ravel().astype(npt), dtype=warp_dtype(dtype), device=device)
    out = wp.zeros((r.size, 4), dtype=warp_dtype(dtype), device=device)
    wp.launch(_eval_kernel(name, dim, dtype), dim=r.size, inputs=[rw, hw, out], device=device)
    o = out.numpy()
    return tuple(o[:, k].reshape(r.shape) for k in range(4 if over_r else 3))
