# NOTE: no `from __future__ import annotations` here: Warp must evaluate kernel annotations.
"""The neighbour passes of the weakly-compressible scheme (docs/theory.md §3), each built once per variant through
the gather builder (:func:`warp_sph.gather.gather_kernel`): the interaction loop (continuity, momentum and the
per-particle dt bound in one loop), the Adami wall state, delta+ shifting and the summation density. The
element-wise kernels (EOS, h from volume, health, diagnostics) are in :mod:`.elementwise`.
"""

import functools
from typing import NamedTuple

import warp as wp

from warp_sph import factory, laplacian
from warp_sph.gather import gather_kernel, pair_geometry
from warp_sph.kernels import kernel_functions
from warp_sph.registry import operator_info
from warp_sph.types import warp_types

from .physics import density_funcs, pair_terms, physics_struct


# -------------------------------------------------------------------------------------------- interaction


@functools.cache
def interaction_args(dtype: str, tensor: bool = False):
    """tensor: lap_n holds the records of a tensor-normalised Laplacian (warp_sph.laplacian.tensor_moment)."""
    T, vec, mat = warp_types(dtype)
    M = laplacian.tensor_moment(dtype) if tensor else T

    @wp.struct
    class InteractionArgs:
        nf: int  # particles [0, nf) are fluid, the rest walls
        phys: physics_struct(dtype)
        v: wp.array(dtype=vec)
        rho: wp.array(dtype=T)  # rho - rho0
        m: wp.array(dtype=T)
        p: wp.array(dtype=T)
        h: wp.array(dtype=T)
        grad_h: wp.array(dtype=vec)
        B: wp.array(dtype=mat)
        q: wp.array(dtype=vec)  # row-sum correction (operators that read it)
        lap_n: wp.array(dtype=M)  # particle moments of a normalised viscosity Laplacian (fluid rows)
        wall_v: wp.array(dtype=vec)
        wall_n: wp.array(dtype=vec)  # the walls' unit normals into the fluid (wall_artificial_viscosity = normal)
        grad_rho: wp.array(dtype=vec)
        dv: wp.array(dtype=vec)
        drho: wp.array(dtype=T)
        dt_bound: wp.array(dtype=T)
        # [nu, alpha, c0, delta]: read by the differentiable variant only, in place of phys's (Warp returns no
        # adjoint for a struct's scalar); the forward kernels read phys and leave it unset
        par: wp.array(dtype=T)

    return InteractionArgs


@functools.cache
def interaction_kernel(div_op: str, grad_op: str, kernel: str, dim: int, dtype: str, periodic: tuple, terms: tuple,
                       visc_op: str = "morris", differentiable: bool = False):
    """The fused neighbour loop of the fluid particles (ordered by cell):

        d rho_i/dt = -rho_i <div u>_i + delta h c0 sum_j V_j psi_ij . gradW_ij
        d u_i/dt   = -<grad p>_i / rho_i + g + <nu lap u>_i - sum_j m_j Pi_ij gradW_ij

    with <div u> from the `divergence` operator and <grad p> from the `pressure_gradient` operator (their pair
    terms with weights V_j = m_j / rho_j), <nu lap u> from the `viscosity` Laplacian's pair weight (normalised
    ones by the fluid rows' moments lap_n; a wall neighbour takes the row's own), and the per-particle bound min(h/(c0 + |u|), sqrt(h/|a|), h^2/(2 nu)).

    differentiable: the backward-enabled variant (schemes/wcsph/adjoint.py), the same arithmetic with nu, alpha, c0
    and delta read from ``args.par`` (one array, so that they get adjoints) instead of ``args.phys``."""
    T, vec, mat = warp_types(dtype)
    sd, sp = operator_info(div_op), operator_info(grad_op)
    gh = sd.needs_grad_h or sp.needs_grad_h
    ctx_div = factory.context_func(div_op, kernel, dim, dtype)
    ctx_p = factory.context_func(grad_op, kernel, dim, dtype)
    kf = kernel_functions(kernel, dim, dtype)
    pair_div, pair_p = sd.pair, sp.pair
    inputs = factory.particle_inputs_func(dtype, gh, sd.needs_correction or sp.needs_correction,
                                          sd.needs_row_sum or sp.needs_row_sum, sd.needs_moments or sp.needs_moments)
    gravity = "gravity" in terms
    laminar = "laminar_viscosity" in terms
    artificial = "artificial_viscosity" in terms
    # the artificial viscosity of the fluid pairs only (a free-slip wall then has no friction at all), or at the
    # walls with the velocity mirrored across the wall's normal (the normal approach resisted, no friction along it)
    av_fluid_only = "wall_pairs_inviscid" in terms
    av_wall_normal = "wall_pairs_av_normal" in terms
    antuono = "diffusion_antuono" in terms
    diffusion = antuono or "diffusion_molteni" in terms
    walls = "walls" in terms
    no_slip = "no_slip" in terms
    wall_div_plain = "wall_divergence_uncorrected" in terms
    wall_grad_plain = "wall_gradient_uncorrected" in terms
    laminar_viscosity, artificial_viscosity, density_diffusion = pair_terms(dtype, antuono)
    visc_weight = laplacian.weight_func(visc_op, kernel, dim, dtype)
    normalised = laminar and laplacian.laplacian_info(visc_op).normalised
    D = dim
    Args = interaction_args(dtype, laplacian.laplacian_info(visc_op).tensor)

    @wp.func
    def coefficients(a: Args):
        return a.phys.nu, a.phys.alpha, a.phys.c0, a.phys.delta

    @wp.func
    def coefficients_ad(a: Args):
        return a.par[0], a.par[1], a.par[2], a.par[3]

    coeffs = coefficients_ad if differentiable else coefficients

    @wp.struct
    class Acc:
        v: vec
        rho: T
        V: T
        p: T
        inputs: factory.particle_inputs_struct(dtype)
        gr: vec
        div: T
        gp: vec
        acc: vec
        drho_diff: T
        n: laplacian.moment_type(visc_op, dtype)

    @wp.func
    def init(a: Args, i: int):
        s = Acc()
        if wp.static(normalised):
            s.n = a.lap_n[i]
        s.v = a.v[i]
        s.rho = a.phys.rho0 + a.rho[i]  # rho holds rho - rho0
        s.V = a.m[i] / s.rho
        s.p = a.p[i]
        s.inputs = inputs(a.grad_h, a.B, a.q, i)
        if wp.static(antuono):
            s.gr = a.grad_rho[i]
        return s

    @wp.func
    def pair(a: Args, q: pair_geometry(dtype), s: Acc):
        j = q.j
        inj = inputs(a.grad_h, a.B, a.q, j)
        rhoj = a.phys.rho0 + a.rho[j]
        Vj = a.m[j] / rhoj
        vj = a.v[j]
        if wp.static(wall_div_plain):  # the wall pairs without B_i, B_j (docs/validation.md §2.3)
            own = s.inputs
            other = inj
            if j >= a.nf:
                own.B = wp.identity(n=3, dtype=T)
                other.B = own.B
            cd = ctx_div(q, s.V, Vj, own, other)
            if wp.static(wall_grad_plain):
                cp = ctx_p(q, s.V, Vj, own, other)
            else:
                cp = ctx_p(q, s.V, Vj, s.inputs, inj)
        else:
            cd = ctx_div(q, s.V, Vj, s.inputs, inj)
            cp = ctx_p(q, s.V, Vj, s.inputs, inj)
        for c in range(wp.static(D)):
            s.div = s.div + Vj * pair_div(s.v[c], vj[c], cd)[c]
        s.gp = s.gp + Vj * pair_p(s.p, a.p[j], cp)
        hij = T(0.5) * (q.h_i + q.h_j)
        fac = kf.dWdr_r(q.r, hij)
        nu, alpha, c0, delta = coeffs(a)
        if wp.static(laminar):
            vv = vj
            use = True
            nj = s.n
            if wp.static(walls):
                if j >= a.nf:
                    if wp.static(no_slip):
                        vv = a.wall_v[j]
                    else:
                        use = False
            if wp.static(normalised):
                if j < a.nf:
                    nj = a.lap_n[j]
            if use:
                lam = visc_weight(q.x_ij, q.r2, q.r, q.h_i, q.h_j, s.n, nj)
                s.acc = s.acc + laminar_viscosity(a.m[j], s.rho, rhoj, nu, lam, s.v - vv)
        if wp.static(artificial):
            vij = s.v - vj
            use_av = True
            if wp.static(av_fluid_only or av_wall_normal):
                if j >= a.nf:
                    if wp.static(av_fluid_only):
                        use_av = False
                    else:  # u_i - u_ghost with u_ghost = u_i - 2 ((u_i - u_w).n_w) n_w
                        nw = a.wall_n[j]
                        vij = (T(2.0) * wp.dot(vij, nw)) * nw
            if use_av:
                s.acc = s.acc + artificial_viscosity(a.m[j], s.rho, rhoj, alpha, c0, q.x_ij, q.r2, hij, fac, vij)
        if wp.static(diffusion):
            if j < a.nf:
                grj = vec()
                if wp.static(antuono):
                    grj = a.grad_rho[j]
                s.drho_diff = s.drho_diff + Vj * density_diffusion(a.rho[j] - a.rho[q.i], s.gr, grj, q.x_ij, fac)
        return s

    @wp.func
    def finish(a: Args, i: int, s: Acc):
        hi = a.h[i]
        nu, alpha, c0, delta = coeffs(a)
        acc = s.acc - s.gp / s.rho
        if wp.static(gravity):
            acc = acc + a.phys.g
        a.dv[i] = acc
        rate = -s.rho * s.div
        if wp.static(diffusion):
            rate = rate + delta * hi * c0 * s.drho_diff
        a.drho[i] = rate
        bound = hi / (c0 + wp.length(s.v))
        amag = wp.length(acc)
        if amag > T(0.0):
            bound = wp.min(bound, wp.sqrt(hi / amag))
        if wp.static(laminar):
            bound = wp.min(bound, T(0.5) * hi * hi / nu)
        a.dt_bound[i] = bound

    return gather_kernel("wcsph_interaction", dtype, periodic, True, Args, init, pair, finish,
                         differentiable=differentiable)


# --------------------------------------------------------------------------------------------------- walls


@functools.cache
def wall_args(dtype: str):
    T, vec, _ = warp_types(dtype)

    @wp.struct
    class WallArgs:
        nf: int
        phys: physics_struct(dtype)
        v: wp.array(dtype=vec)
        rho: wp.array(dtype=T)
        p: wp.array(dtype=T)
        m: wp.array(dtype=T)
        depth: wp.array(dtype=T)  # linear: the wall particles' depths (negative: not yet measured)
        wall_v: wp.array(dtype=vec)

    return WallArgs


class NoSlip(NamedTuple):
    """A no-slip extrapolation of the wall pass: what it does, and whether it keeps per-wall depths (a state)."""
    summary: str
    depths: bool


#: the no-slip extrapolations of the wall pass (`no_slip_extrapolation`), by name
NO_SLIP_EXTRAPOLATIONS = {
    "shepard": NoSlip("Adami et al. (2012): u_w = 2 u_wall - u~, u~ the Shepard average of the fluid neighbours (the "
                      "no-slip surface falls midway between the wall particle and the fluid centroid it sees)", False),
    "linear": NoSlip("Morris et al. (1997) style, with the Shepard average: u_w = u_wall - beta (u~ - u_wall), beta = "
                     "d_w / d~ (capped at 4), d_w the wall particle's depth (its nearest fluid neighbour's distance "
                     "less half that neighbour's spacing, measured the first time it sees fluid: at set-up, on the "
                     "lattice), d~ the fluid centroid's height above the surface: exact for a linear profile", True),
}

#: the cap on the linear extrapolation's ratio of depths
LINEAR_BETA_MAX = 4.0


@functools.cache
def wall_kernel(kernel: str, dim: int, dtype: str, periodic: tuple, gravity: bool, extrapolation: str = "shepard",
                free_slip_ghost: bool = False):
    """Adami et al. (2012): wall pressure p_w = (sum_f p_f W_wf + g . sum_f rho_f x_wf W_wf) / sum_f W_wf,
    density from the inverse EOS, and the no-slip velocity extrapolated from the fluid neighbours
    (`extrapolation`, one of :data:`NO_SLIP_EXTRAPOLATIONS`): 2 u_w - u~ (shepard) or u_w - beta (u~ - u_w) with
    beta the ratio of the wall particle's depth to the fluid centroid's distance from the surface (linear).

    free_slip_ghost: a free-slip wall (no viscous wall term, so nothing else reads wall_v) stores the Shepard
    average u~ of its fluid neighbours instead (zero normal gradient of the velocity): the ghost velocity that the
    Taylor correction of shifted fields reads at the walls (shifting_correction = taylor)."""
    linear = NO_SLIP_EXTRAPOLATIONS[extrapolation].depths and not free_slip_ghost
    T, vec, _ = warp_types(dtype)
    kf = kernel_functions(kernel, dim, dtype)
    density_deviation = density_funcs(dtype)[1]
    Args = wall_args(dtype)

    @wp.struct
    class Acc:
        sw: T
        spw: T
        srr: vec
        sv: vec
        sx: vec  # sum_f W_wf x_wf (linear: the fluid centroid seen from the wall particle)
        rmin: T  # linear: the nearest fluid neighbour's distance and volume
        vmin: T

    @wp.func
    def fluid_only(a: Args, i: int, j: int):
        return j < a.nf

    @wp.func
    def init(a: Args, i: int):
        s = Acc()
        if wp.static(linear):
            s.rmin = T(1.0e30)
        return s

    @wp.func
    def pair(a: Args, q: pair_geometry(dtype), s: Acc):
        j = q.j
        Wij = kf.W(q.r, T(0.5) * (q.h_i + q.h_j))
        s.sw = s.sw + Wij
        s.spw = s.spw + a.p[j] * Wij
        s.srr = s.srr + ((a.phys.rho0 + a.rho[j]) * Wij) * q.x_ij
        s.sv = s.sv + Wij * a.v[j]
        if wp.static(linear):
            s.sx = s.sx + Wij * q.x_ij
            if q.r < s.rmin:
                s.rmin = q.r
                s.vmin = a.m[j] / (a.phys.rho0 + a.rho[j])
        return s

    @wp.func
    def finish(a: Args, i: int, s: Acc):
        pw = a.phys.p_bg
        vt = a.v[i]
        if s.sw > T(1.0e-12):
            pw = s.spw
            if wp.static(gravity):
                pw = pw + wp.dot(a.phys.g, s.srr)
            pw = pw / s.sw
            vt = s.sv / s.sw
        if a.phys.wall_clamp != 0:
            pw = wp.max(pw, a.phys.p_bg)
        a.p[i] = pw
        if pw == a.phys.p_bg:  # (no fluid neighbour, or clamped: the inverse EOS of p_bg is 0 exactly; most walls)
            a.rho[i] = T(0.0)
        else:
            a.rho[i] = density_deviation(a.phys, pw)
        if wp.static(free_slip_ghost):
            a.wall_v[i] = vt
        elif wp.static(not linear):
            a.wall_v[i] = T(2.0) * a.v[i] - vt
        else:
            beta = T(1.0)
            if s.sw > T(1.0e-12):
                dw = a.depth[i]  # the wall particle's depth below the no-slip surface
                half = T(0.5) * wp.pow(s.vmin, T(1.0 / float(dim)))
                if dw < T(0.0):  # first seen by fluid (at set-up: the lattice), walls do not move
                    dw = wp.max(s.rmin - half, T(0.0))
                    a.depth[i] = dw
                db = wp.length(s.sx / s.sw) - dw  # the fluid centroid's height above it
                if db > T(0.05) * half:
                    beta = wp.min(dw / db, T(LINEAR_BETA_MAX))
            a.wall_v[i] = a.v[i] - beta * (vt - a.v[i])

    k = gather_kernel("wcsph_walls" + ("_free_slip_ghost" if free_slip_ghost else ""), dtype, periodic, True, Args,
                      init, pair, finish, candidate=fluid_only)
    k.below_split_only = True  # (the split of the wall rows is the fluid count, a.nf)
    return k


# ------------------------------------------------------------------------------------------------ shifting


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
    g_w = factory.pair_gradient_func(kernel, dim, dtype, "mean_h", False, False)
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
    g_w = factory.pair_gradient_func(kernel, dim, dtype, "mean_h", False, False)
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


# ----------------------------------------------------------------------------------------- summation density


@functools.cache
def summation_args(dtype: str):
    T, vec, _ = warp_types(dtype)

    @wp.struct
    class SummationArgs:
        rho0: T
        m: wp.array(dtype=T)
        h: wp.array(dtype=T)
        rho: wp.array(dtype=T)

    return SummationArgs


@functools.cache
def summation_kernel(kernel: str, dim: int, dtype: str, periodic: tuple):
    """rho_i = sum_j m_j W_ij over every neighbour, self included (fluid particles; walls keep theirs)."""
    T, vec, _ = warp_types(dtype)
    kf = kernel_functions(kernel, dim, dtype)
    Args = summation_args(dtype)

    @wp.func
    def init(a: Args, i: int):
        return a.m[i] * kf.W(T(0.0), a.h[i])

    @wp.func
    def pair(a: Args, q: pair_geometry(dtype), s: T):
        return s + a.m[q.j] * kf.W(q.r, T(0.5) * (q.h_i + q.h_j))

    @wp.func
    def finish(a: Args, i: int, s: T):
        a.rho[i] = s - a.rho0  # stored as the deviation

    return gather_kernel("wcsph_summation", dtype, periodic, True, Args, init, pair, finish)
