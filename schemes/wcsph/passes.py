# NOTE: no `from __future__ import annotations` here: Warp must evaluate kernel annotations.
"""The neighbour passes of the weakly-compressible scheme (docs/theory.md §3), each built once per variant through
the gather builder (:func:`warp_sph.gather.gather_kernel`): the interaction loop (continuity, momentum and the
per-particle dt bound in one loop) and the summation density (the walls and shifting a tank shares are in
:mod:`warp_sph_schemes.tank`). The
element-wise kernels (EOS, h from volume, health, diagnostics) are in :mod:`.elementwise`.
"""

import functools

import warp as wp

from warp_sph.plugin import (context_func, gather_kernel, kernel_functions, laplacian_info, moment_type, operator_info,
                             pair_geometry, particle_inputs_func, particle_inputs_struct, tensor_moment, warp_types,
                             weight_func)

from ..tank.physics import pair_terms, physics_struct


@functools.cache
def interaction_args(dtype: str, tensor: bool = False):
    """tensor: lap_n holds the records of a tensor-normalised Laplacian (warp_sph.laplacian.tensor_moment)."""
    T, vec, mat = warp_types(dtype)
    M = tensor_moment(dtype) if tensor else T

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
    ones by the fluid rows' moments lap_n; a wall neighbour takes the row's own), and the per-particle bound
    min(h/(c0 + |u|), sqrt(h/|a|), h^2/(2 nu)).

    differentiable: the backward-enabled variant (schemes/wcsph/adjoint.py), the same arithmetic with nu, alpha, c0
    and delta read from ``args.par`` (one array, so that they get adjoints) instead of ``args.phys``."""
    T, vec, mat = warp_types(dtype)
    sd, sp = operator_info(div_op), operator_info(grad_op)
    gh = sd.needs_grad_h or sp.needs_grad_h
    ctx_div = context_func(div_op, kernel, dim, dtype)
    ctx_p = context_func(grad_op, kernel, dim, dtype)
    kf = kernel_functions(kernel, dim, dtype)
    pair_div, pair_p = sd.pair, sp.pair
    inputs = particle_inputs_func(dtype, gh, sd.needs_correction or sp.needs_correction,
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
    # the continuity's wall pairs with the fluid's normal velocity mirrored across the wall: wall_v holds the wall
    # pass's extrapolation u_w - beta (u~ - u_w) (beta = 1: Adami's; linear: the depth ratio), whose normal part is
    # taken; ghost_is_shepard: wall_v holds u~ itself (the free-slip ghost the Taylor shifting correction reads)
    wall_mirrored = "wall_divergence_mirrored" in terms
    ghost_is_shepard = "wall_ghost_shepard" in terms
    laminar_viscosity, artificial_viscosity, density_diffusion = pair_terms(dtype, antuono)
    visc_weight = weight_func(visc_op, kernel, dim, dtype)
    normalised = laminar and laplacian_info(visc_op).normalised
    D = dim
    Args = interaction_args(dtype, laplacian_info(visc_op).tensor)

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
        inputs: particle_inputs_struct(dtype)
        gr: vec
        div: T
        gp: vec
        acc: vec
        drho_diff: T
        n: moment_type(visc_op, dtype)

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
        vd = vj
        if wp.static(wall_mirrored):
            if j >= a.nf:
                nw = a.wall_n[j]
                if wp.static(ghost_is_shepard):
                    vd = vj - wp.dot(a.wall_v[j] - vj, nw) * nw
                else:
                    vd = vj + wp.dot(a.wall_v[j] - vj, nw) * nw
        for c in range(wp.static(D)):
            s.div = s.div + Vj * pair_div(s.v[c], vd[c], cd)[c]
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
