# NOTE: no `from __future__ import annotations` here: Warp must evaluate kernel annotations.
"""The passes of the SPH-ALE scheme: the Riemann pair-flux loop (one gather pass per right-hand side, through
:func:`warp_sph.gather.gather_kernel`) and its element-wise kernels (primitive variables from the conserved ones,
the MUSCL packing). Walls, EOS, health and diagnostics are the wcsph scheme's kernels, imported.

Per fluid particle i (docs/theory.md §3.5; A_ij the `flux` operator's antisymmetric pair gradient, n_ij =
(x_j - x_i)/r_ij, v0 = u, v0_ij = (v0_i + v0_j)/2, (u*, p*, rho*) the Riemann star state along n_ij):

    d w_i/dt      =  w_i sum_j w_j (v0_j - v0_i).A_ij
    d (w rho)_i/dt = -w_i sum_j w_j 2 rho* (u_E - v0_ij).A_ij                       u_E = u* n_ij + (u_bar)_t
    d (w rho u)_i/dt = -w_i sum_j w_j 2 [rho* u_E (u_E - v0_ij).A_ij + p* A_ij] + m_i g + m_i <nu lap u>_i

Wall neighbours (Adami dummy particles: p_w, rho_w extrapolated from the fluid by the wcsph wall pass) enter with
the mirrored state: u_R = 2 u_w.n - u_L, so that the star state's interface moves with the wall; the mass flux and
the convective momentum flux through a wall are zero (impermeable), the pressure flux is p*_iw A_iw.
"""

import functools

import warp as wp

from warp_sph.plugin import (check_choice, context_func, gather_kernel, inputs_for, laplacian_info, moment_type,
                             operator_info, pair_geometry, particle_inputs_struct, tensor_moment, warp_types,
                             weight_func)

from ..tank.physics import density_funcs, pair_terms, physics_struct
from .riemann import solver_func, tait_funcs

#: the Zhang, Hu & Adams (2017) limiter constant eta of dissipation="limited"
ETA = 3.0


@functools.cache
def limiter_funcs(dtype: str) -> dict:
    """MUSCL limiters L(a, b) of the gradient jump a and the central jump b, odd in (a, b) (exact antisymmetry)."""
    T = warp_types(dtype)[0]

    @wp.func
    def minmod(a: T, b: T):
        out = T(0.0)
        if a * b > T(0.0):
            out = wp.sign(a) * wp.min(wp.abs(a), wp.abs(b))
        return out

    @wp.func
    def van_leer(a: T, b: T):
        out = T(0.0)
        if a * b > T(0.0):
            out = T(2.0) * a * b / (a + b)
        return out

    @wp.func
    def unlimited(a: T, b: T):
        return a

    return {"minmod": minmod, "van_leer": van_leer, "none": unlimited}


LIMITERS = ("minmod", "van_leer", "none")


@functools.cache
def dissipation_funcs(dtype: str) -> dict:
    """The factor on the Riemann solver's pressure dissipation p* - p_bar, from (u_L - u_R, c_bar):
    full 1; limited min(eta max(u_L - u_R, 0) / c_bar, 1) (Zhang, Hu & Adams 2017: none in expansion, growing with
    the compression jump); mass 0 (momentum takes the centred pressure: the solver's dissipation acts on the mass
    flux, i.e. on the density and pressure field, only)."""
    T = warp_types(dtype)[0]

    @wp.func
    def full(jump: T, c: T):
        return T(1.0)

    @wp.func
    def limited(jump: T, c: T):
        return wp.min(T(ETA) * wp.max(jump, T(0.0)) / c, T(1.0))

    @wp.func
    def mass(jump: T, c: T):
        return T(0.0)

    return {"full": full, "limited": limited, "mass": mass}


DISSIPATIONS = ("full", "limited", "mass")


#: the wall pair's mirrored state (`wall_mirror`), by name
WALL_MIRRORS = {
    "pair": "the velocity's component along the pair direction reflected in the wall's frame: u_R.e = 2 u_w.e - "
            "u_L.e (a velocity along the wall meets a jump on oblique pairs: a Riemann friction of order rho0 c0 "
            "|u| at a free-slip wall)",
    "normal": "the velocity reflected across the wall's normal n_w: u_R = u_L - 2 ((u_L - u_w).n_w) n_w (free-slip "
              "walls of a case that gives normals; no jump for a velocity along the wall)",
}


@functools.cache
def flux_args(dtype: str, tensor: bool = False):
    T, vec, mat = warp_types(dtype)
    M = tensor_moment(dtype) if tensor else T

    @wp.struct
    class FluxArgs:
        nf: int  # particles [0, nf) are fluid, the rest walls
        phys: physics_struct(dtype)
        w: wp.array(dtype=T)  # volumes (weights)
        v: wp.array(dtype=vec)  # fluid velocity; wall velocity (prescribed)
        rho: wp.array(dtype=T)  # rho - rho0 (walls: from the extrapolated pressure)
        p: wp.array(dtype=T)
        grad_h: wp.array(dtype=vec)
        B: wp.array(dtype=mat)
        q: wp.array(dtype=vec)  # row-sum correction (operators that read it)
        lap_n: wp.array(dtype=M)
        wall_v: wp.array(dtype=vec)  # no-slip viscous velocity of the walls
        wall_n: wp.array(dtype=vec)  # the walls' unit normals into the fluid (wall_mirror = normal)
        slope: wp.array2d(dtype=vec)  # MUSCL gradients of (p, u_x, u_y, u_z) (order 2)
        h: wp.array(dtype=T)
        dm: wp.array(dtype=T)
        dP: wp.array(dtype=vec)
        dw: wp.array(dtype=T)
        transport: wp.array(dtype=vec)
        dt_bound: wp.array(dtype=T)
        shift: wp.array(dtype=vec)  # delta+ shift over the time scale tau (quasi-Lagrangian transport)
        inv_tau: T

    return FluxArgs


@functools.cache
def flux_kernel(operator: str, kernel: str, dim: int, dtype: str, periodic: tuple, terms: tuple, riemann: str,
                order: int, limiter: str, dissipation: str, visc_op: str, shifting: bool = False,
                wall_mirror: str = "pair"):
    """The fused pair loop of the fluid particles (ordered by cell): the mass, momentum and volume rates, the
    transport velocity and the per-particle dt bound min(h/(c0 + |u|), sqrt(h/|a|), h^2/(2 nu)).

    wall_mirror (one of :data:`WALL_MIRRORS`): the wall pair's mirrored state reflects the velocity along the pair
    direction (pair) or across the wall's normal (normal: u_R = u_L - 2 ((u_L - u_w).n_w) n_w, so that a velocity
    along the wall meets no jump and no Riemann dissipation)."""
    check_choice("wall_mirror", wall_mirror, tuple(WALL_MIRRORS))
    across_normal = wall_mirror == "normal"
    T, vec, mat = warp_types(dtype)
    spec = operator_info(operator)
    inputs = inputs_for(spec, dtype)
    context = context_func(operator, kernel, dim, dtype)
    flux_pair = spec.flux_pair
    solve = solver_func(riemann, dtype)
    limit = limiter_funcs(dtype)[limiter]
    damp = dissipation_funcs(dtype)[dissipation]
    pressure, density_deviation = density_funcs(dtype)
    sound_speed, sound_speed_p = tait_funcs(dtype)[:2]
    laminar_viscosity = pair_terms(dtype, False)[0]
    gravity = "gravity" in terms
    laminar = "laminar_viscosity" in terms
    walls = "walls" in terms
    no_slip = "no_slip" in terms
    visc_weight = weight_func(visc_op, kernel, dim, dtype)
    normalised = laminar and laplacian_info(visc_op).normalised
    muscl = order == 2
    half, two = T(0.5), T(2.0)
    Args = flux_args(dtype, laplacian_info(visc_op).tensor)

    @wp.struct
    class Acc:
        w: T
        v: vec
        v0: vec
        d: T
        p: T
        c: T
        inputs: particle_inputs_struct(dtype)
        gp: vec  # MUSCL gradients of p and of u's components
        gu0: vec
        gu1: vec
        gu2: vec
        n: moment_type(visc_op, dtype)
        mass: T
        mom: vec
        vol: T
        visc: vec

    @wp.func
    def init(a: Args, i: int):
        s = Acc()
        s.w = a.w[i]
        s.v = a.v[i]
        s.v0 = s.v
        if wp.static(shifting):  # v0 = u + du, du = the delta+ shift per time scale tau (Oger et al. 2016)
            s.v0 = s.v + a.inv_tau * a.shift[i]
        s.d = a.rho[i]
        s.p = a.p[i]
        s.c = sound_speed(a.phys, s.d)
        s.inputs = inputs(a.grad_h, a.B, a.q, i)
        if wp.static(muscl):
            s.gp = a.slope[i, 0]
            s.gu0 = a.slope[i, 1]
            s.gu1 = a.slope[i, 2]
            s.gu2 = a.slope[i, 3]
        if wp.static(normalised):
            s.n = a.lap_n[i]
        return s

    @wp.func
    def star(phys: physics_struct(dtype), dL: T, uL: T, pL: T, cL: T, dR: T, uR: T, pR: T, cR: T):
        us, ps, ds = solve(phys, dL, uL, pL, cL, dR, uR, pR, cR)
        cbar = half * (cL + cR)
        pbar = half * (pL + pR)
        return us, pbar + damp(uL - uR, cbar) * (ps - pbar), ds

    @wp.func
    def pair(a: Args, q: pair_geometry(dtype), s: Acc):
        j = q.j
        wj = a.w[j]
        A = flux_pair(context(q, s.w, wj, s.inputs, inputs(a.grad_h, a.B, a.q, j)))
        nv = -q.x_ij / q.r  # from i to j
        vj = a.v[j]
        v0j = vj
        if wp.static(shifting):
            v0j = vj + a.inv_tau * a.shift[j]  # walls: no shift (zero rows)
        dj = a.rho[j]
        pj = a.p[j]
        is_wall = False
        if wp.static(walls):
            is_wall = j >= a.nf
        if is_wall:
            # the mirrored state: normal velocity reflected in the wall's frame, the wall's extrapolated pressure
            uLn = wp.dot(s.v, nv)
            uRn = two * wp.dot(vj, nv) - uLn
            if wp.static(across_normal):
                nw = a.wall_n[j]
                uRn = wp.dot(s.v - (two * wp.dot(s.v - vj, nw)) * nw, nv)
            us, ps, ds = star(a.phys, s.d, uLn, s.p, s.c, dj, uRn, pj, sound_speed(a.phys, dj))
            s.mom = s.mom + (two * wj * ps) * A
        else:
            uL = s.v
            uR = vj
            pL = s.p
            pR = pj
            dL = s.d
            dR = dj
            cL = s.c
            cR = T(0.0)
            if wp.static(muscl):
                dx = -q.x_ij  # x_j - x_i
                sj0 = a.slope[j, 0]
                sj1 = a.slope[j, 1]
                sj2 = a.slope[j, 2]
                sj3 = a.slope[j, 3]
                jp = pj - s.p
                pL = s.p + half * limit(wp.dot(s.gp, dx), jp)
                pR = pj - half * limit(wp.dot(sj0, dx), jp)
                ju = vj - s.v
                uL = s.v + half * vec(limit(wp.dot(s.gu0, dx), ju[0]), limit(wp.dot(s.gu1, dx), ju[1]),
                                      limit(wp.dot(s.gu2, dx), ju[2]))
                uR = vj - half * vec(limit(wp.dot(sj1, dx), ju[0]), limit(wp.dot(sj2, dx), ju[1]),
                                     limit(wp.dot(sj3, dx), ju[2]))
                dL = density_deviation(a.phys, pL)
                dR = density_deviation(a.phys, pR)
                cL = sound_speed_p(a.phys, dL, pL)  # the reconstructed states' densities came from their pressures
                cR = sound_speed_p(a.phys, dR, pR)
            else:
                cR = sound_speed(a.phys, dj)
            us, ps, ds = star(a.phys, dL, wp.dot(uL, nv), pL, cL, dR, wp.dot(uR, nv), pR, cR)
            ub = half * (uL + uR)
            uE = us * nv + (ub - wp.dot(ub, nv) * nv)
            rel = wp.dot(uE - half * (s.v0 + v0j), A)  # (u_E - v0_ij).A_ij
            rhos = a.phys.rho0 + ds
            s.mass = s.mass + two * wj * rhos * rel
            s.mom = s.mom + (two * wj) * ((rhos * rel) * uE + ps * A)
        s.vol = s.vol + wj * wp.dot(v0j - s.v0, A)
        if wp.static(laminar):
            vv = vj
            use = True
            nj = s.n
            if is_wall:
                if wp.static(no_slip):
                    vv = a.wall_v[j]
                else:
                    use = False
            if wp.static(normalised):
                if not is_wall:
                    nj = a.lap_n[j]
            if use:
                rhoi = a.phys.rho0 + s.d
                rhoj = a.phys.rho0 + dj
                lam = visc_weight(q.x_ij, q.r2, q.r, q.h_i, q.h_j, s.n, nj)
                s.visc = s.visc + laminar_viscosity(wj * rhoj, rhoi, rhoj, a.phys.nu, lam, s.v - vv)
        return s

    @wp.func
    def finish(a: Args, i: int, s: Acc):
        mi = s.w * (a.phys.rho0 + s.d)
        a.dm[i] = -s.w * s.mass
        dP = -s.w * s.mom + mi * s.visc
        if wp.static(gravity):
            dP = dP + mi * a.phys.g
        a.dP[i] = dP
        a.dw[i] = s.w * s.vol
        a.transport[i] = s.v0
        hi = a.h[i]
        bound = hi / (a.phys.c0 + wp.length(s.v))
        amag = wp.length(dP) / mi
        if amag > T(0.0):
            bound = wp.min(bound, wp.sqrt(hi / amag))
        if wp.static(laminar):
            bound = wp.min(bound, T(0.5) * hi * hi / a.phys.nu)
        a.dt_bound[i] = bound

    return gather_kernel(f"sph_ale_flux_{riemann}_o{order}{'_shift' if shifting else ''}", dtype, periodic, True,
                         Args, init, pair, finish)


@functools.cache
def elementwise_kernels(dtype: str):
    """(derive, pack): primitive variables of the fluid from the conserved ones (rho' = m/w - rho0, u = P/m, p from
    the EOS) and the MUSCL fields (p, u) of every particle (walls: the extrapolated p and no-slip velocity)."""
    T, vec, _ = warp_types(dtype)
    P = physics_struct(dtype)
    pressure = density_funcs(dtype)[0]

    @wp.kernel(enable_backward=False, module="unique")
    def derive(phys: P, w: wp.array(dtype=T), m: wp.array(dtype=T), mom: wp.array(dtype=vec),
               rho: wp.array(dtype=T), v: wp.array(dtype=vec), p: wp.array(dtype=T)):
        i = wp.tid()
        d = m[i] / w[i] - phys.rho0
        rho[i] = d
        v[i] = mom[i] / m[i]
        p[i] = pressure(phys, d)

    @wp.kernel(enable_backward=False, module="unique")
    def pack(nf: int, p: wp.array(dtype=T), v: wp.array(dtype=vec), wall_v: wp.array(dtype=vec),
             out: wp.array2d(dtype=T)):
        i = wp.tid()
        u = v[i]
        if i >= nf:
            u = wall_v[i]
        out[i, 0] = p[i]
        out[i, 1] = u[0]
        out[i, 2] = u[1]
        out[i, 3] = u[2]

    return derive, pack
