# NOTE: no `from __future__ import annotations` here: Warp must evaluate kernel annotations.
"""delta+ particle shifting (Sun et al. 2017) and the free-surface indicator it reads: the shift of each fluid
particle towards a uniform distribution, with its normal part removed in the free-surface band."""

import functools

import warp as wp

from warp_sph.plugin import gather_kernel, kernel_functions, pair_geometry, pair_gradient_func, warp_types


@functools.cache
def shifting_args(dtype: str):
    T, vec, _ = warp_types(dtype)

    @wp.struct
    class ShiftingArgs:
        clock: wp.array(dtype=T)
        U: T
        dx: T
        # > 0 (variable h): the reference spacing of particle i is its own, h_i / hf, in W(dx_i, h_i) and the
        # cap; 0 (uniform h, the default of a struct left unset): the global dx
        hf: T
        rho0: T
        m: wp.array(dtype=T)
        rho: wp.array(dtype=T)
        h: wp.array(dtype=T)
        # with a free surface: 1 where the surface indicator pass found particle i on the surface (read for the
        # band of its neighbours); unread without one
        surf: wp.array(dtype=wp.int32)
        out: wp.array(dtype=vec)

    return ShiftingArgs


@functools.cache
def surface_indicator_kernel(kernel: str, dim: int, dtype: str, periodic: tuple):
    """The free-surface row of the shifting: surf_i = 1 where the position divergence -sum_j V_j x_ij . gradW_ij
    (d inside a full support, about d / 2 on a flat surface) falls below d - 0.5, else 0; over the fluid, walls
    counted in the sum (a wall fills the support as fluid does)."""
    T, vec, _ = warp_types(dtype)
    g_w = pair_gradient_func(kernel, dim, dtype, "mean_h", False, False)
    Args = shifting_args(dtype)

    @wp.func
    def init(a: Args, i: int):
        return T(0.0)

    @wp.func
    def pair(a: Args, q: pair_geometry(dtype), divr: T):
        gw, gw_ = g_w(q.x_ij, q.r, q.h_i, q.h_j, vec(), vec())
        return divr - (a.m[q.j] / (a.rho0 + a.rho[q.j])) * wp.dot(q.x_ij, gw)

    @wp.func
    def finish(a: Args, i: int, divr: T):
        s = 0
        if divr < T(dim) - T(0.5):
            s = 1
        a.surf[i] = s

    return gather_kernel("wcsph_surface_indicator", dtype, periodic, True, Args, init, pair, finish)


@functools.cache
def shifting_kernel(kernel: str, dim: int, dtype: str, periodic: tuple, free_surface: bool,
                    differentiable: bool = False):
    """delta+ SPH particle shifting (Sun et al. 2017): dx_i = -4 dt U h sum_j [1 + R (W_ij/W(dx))^4] gradW_ij V_j,
    R = 0.2 (CFL Ma (2h)^2 with CFL Ma = dt U / h). dx is the particle's own spacing: the global dx on uniform h,
    dx_i = h_i / h_factor on variable h (args.hf > 0), in W(dx_i) and in the cap 0.2 dx_i; the global dx there made
    W_ij / W(dx) of a fine particle (dx_i = dx / 2.5 at ratio 4) 10^4 times too large, (.)^4 10^17, and moved a
    third of the particles by 0.2 dx = half their own spacing every step (docs/validation.md §2.2). With a free
    surface the normal part is removed over the surface band: particle i and every particle with a surface particle
    (surface_indicator_kernel, args.surf) in its support, i.e. every truncated support, as Sun et al. (2017) do
    with their free-surface and near-surface classes; normal n_i = -sum_j V_j gradW_ij / |.|. Removing it on the
    surface row alone (the position divergence below d - 0.5) left the rows beneath, whose support is truncated too,
    pulled outward along -grad C (docs/validation.md §2.9: a tank at rest had 100 times its spurious speed)."""
    T, vec, _ = warp_types(dtype)
    kf = kernel_functions(kernel, dim, dtype)
    g_w = pair_gradient_func(kernel, dim, dtype, "mean_h", False, False)
    Args = shifting_args(dtype)

    @wp.struct
    class Acc:
        h: T
        dx: T
        Wdx: T
        s: vec
        m0: vec
        band: int

    @wp.func
    def init(a: Args, i: int):
        acc = Acc()
        acc.h = a.h[i]
        acc.dx = a.dx
        if a.hf > T(0.0):
            acc.dx = acc.h / a.hf
        acc.Wdx = kf.W(acc.dx, acc.h)
        if wp.static(free_surface):
            acc.band = a.surf[i]
        return acc

    @wp.func
    def pair(a: Args, q: pair_geometry(dtype), acc: Acc):
        gw, gw_ = g_w(q.x_ij, q.r, q.h_i, q.h_j, vec(), vec())
        Vj = a.m[q.j] / (a.rho0 + a.rho[q.j])
        w = kf.W(q.r, T(0.5) * (q.h_i + q.h_j)) / acc.Wdx
        acc.s = acc.s + (Vj * (T(1.0) + T(0.2) * w * w * w * w)) * gw
        if wp.static(free_surface):
            acc.m0 = acc.m0 + Vj * gw
            acc.band = wp.max(acc.band, a.surf[q.j])
        return acc

    @wp.func
    def finish(a: Args, i: int, acc: Acc):
        d = -(T(4.0) * a.clock[1] * a.U * acc.h) * acc.s
        if wp.static(free_surface):
            if acc.band != 0:
                nm = wp.length(acc.m0)
                if nm > T(0.0):
                    nrm = -acc.m0 / nm
                    d = d - wp.dot(d, nrm) * nrm
        lim = T(0.2) * acc.dx  # never move a particle by more than a fifth of its spacing in one step
        ld = wp.length(d)
        if ld > lim:
            d = d * (lim / ld)
        a.out[i] = d

    return gather_kernel("wcsph_shifting", dtype, periodic, True, Args, init, pair, finish,
                         differentiable=differentiable)
