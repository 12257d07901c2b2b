# NOTE: no `from __future__ import annotations` here: Warp must evaluate kernel annotations.
"""The backward-enabled element-wise kernels of the weakly-compressible scheme's differentiable run
(:mod:`.adjoint`): the EOS, the volumes, the shift, and the integrators' state arithmetic into new arrays, with the
periodic wrap written as one vector expression (Warp's adjoint of an in-place component store doubles it)."""

import functools

import warp as wp

from warp_sph.plugin import warp_types

from ..tank.physics import physics_struct, tait_func


@functools.cache
def wrap_ad_func(dtype: str, periodic: tuple):
    """The periodic wrap of :func:`warp_sph.integrators.wrap_func` (the same numbers) as one vector expression."""
    T, vec, _ = warp_types(dtype)
    per = tuple(periodic) + (False,) * (3 - len(periodic))

    @wp.func
    def axis(x: T, lo: T, L: T):
        return lo + wp.mod(wp.mod(x - lo, L) + L, L)

    @wp.func
    def wrap_ad(xn: vec, lo: vec, L: vec):
        x0 = xn[0]
        x1 = xn[1]
        x2 = xn[2]
        if wp.static(per[0]):
            x0 = axis(x0, lo[0], L[0])
        if wp.static(per[1]):
            x1 = axis(x1, lo[1], L[1])
        if wp.static(per[2]):
            x2 = axis(x2, lo[2], L[2])
        return vec(x0, x1, x2)

    return wrap_ad


@functools.cache
def state_ad_kernels(dtype: str, kind: str, periodic: tuple = ()):
    """(step_from, blend, accumulate) of :func:`warp_sph.integrators.state_kernels` into a new array, dt a host
    value: out = wrap(base + c dt rate), out = a U0 + b (U + dt rate), out = acc + c dt rate."""
    T, vec, _ = warp_types(dtype)
    E = T if kind == "scalar" else vec
    wraps = kind == "vec" and any(periodic)
    wrap = wrap_ad_func(dtype, tuple(periodic)) if wraps else None

    @wp.kernel(enable_backward=True, module="unique")
    def step_from(dt: T, c: T, base: wp.array(dtype=E), rate: wp.array(dtype=E), lo: vec, L: vec,
                  out: wp.array(dtype=E)):
        i = wp.tid()
        val = base[i] + (c * dt) * rate[i]
        if wp.static(wraps):
            val = wrap(val, lo, L)
        out[i] = val

    @wp.kernel(enable_backward=True, module="unique")
    def blend(dt: T, a: T, b: T, U0: wp.array(dtype=E), U: wp.array(dtype=E), rate: wp.array(dtype=E),
              out: wp.array(dtype=E)):
        i = wp.tid()
        out[i] = a * U0[i] + b * (U[i] + dt * rate[i])

    @wp.kernel(enable_backward=True, module="unique")
    def accumulate(dt: T, c: T, rate: wp.array(dtype=E), acc: wp.array(dtype=E), out: wp.array(dtype=E)):
        i = wp.tid()
        out[i] = acc[i] + (c * dt) * rate[i]

    return step_from, blend, accumulate


@functools.cache
def elementwise_ad_kernels(dtype: str, periodic: tuple, gamma: float):
    """(eos, volume, shift): p = B tait(rho') + p_bg with B = par[4] (the forward EOS, physics.tait_func), V = m /
    (rho0 + rho'), x' = wrap(x + d) into new arrays."""
    T, vec, _ = warp_types(dtype)
    P = physics_struct(dtype)
    tait = tait_func(dtype, gamma)
    wrap = wrap_ad_func(dtype, tuple(periodic))

    @wp.kernel(enable_backward=True, module="unique")
    def eos(phys: P, par: wp.array(dtype=T), rho: wp.array(dtype=T), p: wp.array(dtype=T)):
        i = wp.tid()
        p[i] = par[4] * tait(phys, rho[i]) + phys.p_bg

    @wp.kernel(enable_backward=True, module="unique")
    def volume(m: wp.array(dtype=T), rho: wp.array(dtype=T), rho0: T, out: wp.array(dtype=T)):
        i = wp.tid()
        out[i] = m[i] / (rho0 + rho[i])

    @wp.kernel(enable_backward=True, module="unique")
    def shift(x: wp.array(dtype=vec), d: wp.array(dtype=vec), lo: vec, L: vec, out: wp.array(dtype=vec)):
        i = wp.tid()
        out[i] = wrap(x[i] + d[i], lo, L)

    return eos, volume, shift
