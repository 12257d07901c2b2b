# NOTE: no `from __future__ import annotations` here: Warp must evaluate kernel annotations.
"""Weakly-compressible SPH for free-surface Navier-Stokes flows, in the style of SPH-Flow (theory.md §3).

    d rho_i / dt = -rho_i <div u>_i + delta h c0 sum_j V_j psi_ij . gradW_ij          (continuity, delta-SPH)
    d u_i / dt   = -<grad p>_i / rho_i + g + <nu lap u>_i + Pi_ij terms               (momentum)
    p            = B ((rho / rho0)^gamma - 1) + p_bg,   B = rho0 c0^2 / gamma          (Tait)

<div u> comes from the `divergence` operator slot (default `classic`, the difference form) and <grad p>
from the `pressure_gradient` slot (default `conservative`, its exact adjoint, so that the semi-discrete
energy exchange between the two is exact, theory.md §2.2 item 2). Both are registered operators used
through their pair terms with weights V_j = m_j / rho_j. Laminar viscosity: Morris et al. (1997);
artificial viscosity: Monaghan (1992); density diffusion: Molteni & Colagrossi (2009) or Antuono et al.
(2010); walls: the generalised wall boundary of Adami, Hu & Adams (2012) (dummy particles with pressure
extrapolated from the fluid, no-slip or free-slip); periodic axes by the minimum image. Time integration:
symplectic position Verlet (default, one evaluation per step), predictor-corrector (midpoint) or RK4, with
dt = cfl * min_i min(h_i/(c0 + |u_i|), sqrt(h_i/|a_i|), 0.5 h_i^2/nu) chosen on the device.

Density is stored as its deviation rho' = rho - rho0 (in float32 the continuity increments dt drho/dt of a
stiff case fall below the resolution of rho itself, ~6e-5 at rho0 = 1000; rho' keeps them), and the EOS is
evaluated as B expm1(gamma log1p(rho'/rho0)) so that small pressures keep their digits too.

A case declares its physics; the kernels are built with only those terms (wp.static) and only the passes it
needs are launched (no wall pass without walls, no density-gradient pass without Antuono diffusion).
"""

import functools
import math
import time

import numpy as np
import warp as wp

from warp_sph import factory, timestep
from warp_sph.config import init, numpy_dtype, resolve_device, resolve_dtype
from warp_sph.errors import InputError, check_choice, check_support
from warp_sph.kernels import get_kernel, kernel_functions
from warp_sph.neighbours import CellOrder, NeighbourGrid
from warp_sph.registry import operator_info
from warp_sph.runloop import RunLoop
from warp_sph.simulation import RunResult, SchemeSpec

TERMS = ("gravity", "laminar_viscosity", "artificial_viscosity", "diffusion_molteni", "diffusion_antuono",
         "walls", "no_slip", "summation_density")


@functools.cache
def _params_struct(dtype: str):
    T, vec, _ = factory._types(dtype)

    @wp.struct
    class Physics:
        g: vec
        nu: T
        alpha: T
        delta: T
        c0: T
        rho0: T
        B: T
        gamma: T
        p_bg: T
        wall_clamp: int

    return Physics


@functools.cache
def density_funcs(dtype: str):
    """(eos, density_from_pressure): p(rho') = B expm1(gamma log1p(rho'/rho0)) + p_bg and its inverse, with
    log1p / expm1 accurate for small arguments (Goldberg's and Kahan's forms; Warp has neither builtin)."""
    T = factory._types(dtype)[0]
    P = _params_struct(dtype)

    @wp.func
    def log1p(x: T):
        u = T(1.0) + x
        if u == T(1.0):
            return x
        return wp.log(u) * x / (u - T(1.0))

    @wp.func
    def expm1(y: T):
        u = wp.exp(y)
        if u == T(1.0):
            return y
        um = u - T(1.0)
        if um == T(-1.0):
            return T(-1.0)
        return um * y / wp.log(u)

    @wp.func
    def pressure(phys: P, rho_dev: T):
        return phys.B * expm1(phys.gamma * log1p(rho_dev / phys.rho0)) + phys.p_bg

    @wp.func
    def density_deviation(phys: P, p: T):
        x = wp.max((p - phys.p_bg) / phys.B, T(-1.0 + 1.0e-6))
        return phys.rho0 * expm1(log1p(x) / phys.gamma)

    return pressure, density_deviation


@functools.cache
def interaction_kernel(div_op: str, grad_op: str, kernel: str, dim: int, dtype: str, periodic: tuple, terms: tuple):
    """The fused neighbour loop of the fluid particles: d rho/dt, du/dt and the per-particle dt bound."""
    T, vec, mat = factory._types(dtype)
    P = _params_struct(dtype)
    sd, sp = operator_info(div_op), operator_info(grad_op)
    gh = sd.needs_grad_h or sp.needs_grad_h
    ctx_t, neighbour_test, g_div = factory._loop_parts(kernel, dim, dtype, periodic, sd.pair_gradient,
                                                       sd.needs_grad_h, sd.needs_reverse)
    g_p = factory.pair_gradient_func(kernel, dim, dtype, sp.pair_gradient, sp.needs_grad_h, sp.needs_reverse)
    kf = kernel_functions(kernel, dim, dtype)
    pair_div, pair_p = sd.pair, sp.pair
    inputs = factory.particle_inputs_func(dtype, gh, sd.needs_correction or sp.needs_correction)
    gravity = "gravity" in terms
    laminar = "laminar_viscosity" in terms
    artificial = "artificial_viscosity" in terms
    molteni = "diffusion_molteni" in terms
    antuono = "diffusion_antuono" in terms
    walls = "walls" in terms
    no_slip = "no_slip" in terms
    D = dim
    index = factory.particle_index_func(dtype, True)  # the fluid block [0, nf) is kept sorted by cell

    # the physics terms take fac = (1/r) dW/dr(r, h_ij), so that gradW_ij = fac x_ij and x_ij.gradW_ij / r^2 = fac
    @wp.func
    def laminar_viscosity(mj: T, rhoi: T, rhoj: T, nu: T, r2: T, hij: T, fac: T, vij: vec):
        # Morris et al. (1997) with mu = rho nu: m_j (mu_i + mu_j)/(rho_i rho_j) x.gradW/(r^2 + 0.01 h^2) u_ij
        return (mj * nu * (rhoi + rhoj) * fac * r2 / (rhoi * rhoj * (r2 + T(0.01) * hij * hij))) * vij

    @wp.func
    def artificial_viscosity(mj: T, rhoi: T, rhoj: T, alpha: T, c0: T, xij: vec, r2: T, hij: T, fac: T, vij: vec):
        # Monaghan (1992): -m_j Pi_ij gradW_ij, Pi_ij = -alpha c0 mu_ij / rho_ij for approaching pairs,
        # mu_ij = h u_ij.x_ij / (r^2 + 0.01 h^2), rho_ij = (rho_i + rho_j)/2
        vx = wp.dot(vij, xij)
        out = vec()
        if vx < T(0.0):
            out = (T(2.0) * mj * alpha * c0 * hij * vx * fac / ((r2 + T(0.01) * hij * hij) * (rhoi + rhoj))) * xij
        return out

    @wp.func
    def density_diffusion(dji: T, gri: vec, grj: vec, xij: vec, fac: T):
        # psi_ij . gradW_ij with psi = [2 (rho_j - rho_i) - (grad rho_i + grad rho_j).(x_j - x_i)] (x_j - x_i)/r^2;
        # dji = rho'_j - rho'_i, exact in the deviations
        s = T(2.0) * dji
        if wp.static(antuono):
            s = s + wp.dot(gri + grj, xij)
        return -s * fac

    @wp.kernel(enable_backward=False, module="unique")
    def interaction(ctx: ctx_t, nf: int, phys: P, x: wp.array(dtype=vec), v: wp.array(dtype=vec),
                    rho: wp.array(dtype=T), m: wp.array(dtype=T), p: wp.array(dtype=T), h: wp.array(dtype=T),
                    grad_h: wp.array(dtype=vec), B: wp.array(dtype=mat), wall_v: wp.array(dtype=vec),
                    grad_rho: wp.array(dtype=vec), dv: wp.array(dtype=vec), drho: wp.array(dtype=T),
                    dt_bound: wp.array(dtype=T)):
        i = index(ctx, wp.tid())
        if i < nf:
            xi = x[i]
            vi = v[i]
            rhoi = phys.rho0 + rho[i]  # rho holds rho - rho0
            pi = p[i]
            hi = h[i]
            ghi, Bi = inputs(grad_h, B, i)
            gri = vec()
            grj = vec()
            if wp.static(antuono):
                gri = grad_rho[i]
            div = T(0.0)
            gp = vec()
            acc = vec()
            drho_diff = T(0.0)
            for j in wp.hash_grid_query(ctx.grid, wp.cw_mul(xi, ctx.inv_cell), ctx.query_radius):
                hj = h[j]
                inside, xij, r2 = neighbour_test(ctx, i, j, xi, hi, x[j], hj)
                if inside:
                    r = wp.sqrt(r2)
                    ghj, Bj = inputs(grad_h, B, j)
                    rhoj = phys.rho0 + rho[j]
                    Vj = m[j] / rhoj
                    vj = v[j]
                    gdi, gdj = g_div(xij, r, hi, hj, ghi, ghj)
                    gpi, gpj = g_p(xij, r, hi, hj, ghi, ghj)
                    for c in range(wp.static(D)):
                        div = div + Vj * pair_div(vi[c], vj[c], gdi, gdj, Bi, Bj)[c]
                    gp = gp + Vj * pair_p(pi, p[j], gpi, gpj, Bi, Bj)
                    hij = T(0.5) * (hi + hj)
                    fac = kf.dWdr_r(r, hij)
                    if wp.static(laminar):
                        vv = vj
                        use = True
                        if wp.static(walls):
                            if j >= nf:
                                if wp.static(no_slip):
                                    vv = wall_v[j]
                                else:
                                    use = False
                        if use:
                            acc = acc + laminar_viscosity(m[j], rhoi, rhoj, phys.nu, r2, hij, fac, vi - vv)
                    if wp.static(artificial):
                        acc = acc + artificial_viscosity(m[j], rhoi, rhoj, phys.alpha, phys.c0, xij, r2, hij, fac,
                                                         vi - vj)
                    if wp.static(molteni or antuono):
                        if j < nf:
                            if wp.static(antuono):
                                grj = grad_rho[j]
                            drho_diff = drho_diff + Vj * density_diffusion(rho[j] - rho[i], gri, grj, xij, fac)
            a = acc - gp / rhoi
            if wp.static(gravity):
                a = a + phys.g
            dv[i] = a
            rate = -rhoi * div
            if wp.static(molteni or antuono):
                rate = rate + phys.delta * hi * phys.c0 * drho_diff
            drho[i] = rate
            bound = hi / (phys.c0 + wp.length(vi))
            amag = wp.length(a)
            if amag > T(0.0):
                bound = wp.min(bound, wp.sqrt(hi / amag))
            if wp.static(laminar):
                bound = wp.min(bound, T(0.5) * hi * hi / phys.nu)
            dt_bound[i] = bound

    return interaction


@functools.cache
def wall_kernel(kernel: str, dim: int, dtype: str, periodic: tuple, gravity: bool):
    """Adami et al. (2012): wall pressure, density and no-slip velocity extrapolated from the fluid."""
    T, vec, _ = factory._types(dtype)
    P = _params_struct(dtype)
    ctx_t = factory.neighbour_context(dtype)
    neighbour_test = factory.neighbour_test_func(dtype, periodic)
    kf = kernel_functions(kernel, dim, dtype)
    density_deviation = density_funcs(dtype)[1]

    @wp.kernel(enable_backward=False, module="unique")
    def wall_state(ctx: ctx_t, nf: int, phys: P, x: wp.array(dtype=vec), v: wp.array(dtype=vec),
                   rho: wp.array(dtype=T), p: wp.array(dtype=T), h: wp.array(dtype=T), wall_v: wp.array(dtype=vec)):
        k = wp.tid() + ctx.offset
        i = nf + k
        xi = x[i]
        hi = h[i]
        sw = T(0.0)
        spw = T(0.0)
        srr = vec()
        sv = vec()
        for j in wp.hash_grid_query(ctx.grid, wp.cw_mul(xi, ctx.inv_cell), ctx.query_radius):
            if j < nf:
                inside, xij, r2 = neighbour_test(ctx, i, j, xi, hi, x[j], h[j])
                if inside:
                    Wij = kf.W(wp.sqrt(r2), T(0.5) * (hi + h[j]))
                    sw = sw + Wij
                    spw = spw + p[j] * Wij
                    srr = srr + ((phys.rho0 + rho[j]) * Wij) * xij
                    sv = sv + Wij * v[j]
        pw = phys.p_bg
        vt = v[i]
        if sw > T(1.0e-12):
            pw = spw
            if wp.static(gravity):
                pw = pw + wp.dot(phys.g, srr)
            pw = pw / sw
            vt = sv / sw
        if phys.wall_clamp != 0:
            pw = wp.max(pw, phys.p_bg)
        p[i] = pw
        rho[i] = density_deviation(phys, pw)
        wall_v[i] = T(2.0) * v[i] - vt

    return wall_state


@functools.cache
def shifting_kernel(kernel: str, dim: int, dtype: str, periodic: tuple, free_surface: bool):
    """delta+ SPH particle shifting (Sun et al. 2017): dx_i = -4 dt U h sum_j [1 + R (W_ij/W(dx))^4] gradW_ij V_j,
    R = 0.2 (CFL Ma (2h)^2 with CFL Ma = dt U / h). With a free surface the normal part is removed where the
    position divergence sum_j V_j (x_j - x_i).gradW_ij falls below d - 0.5 (normal: -sum_j V_j gradW_ij)."""
    T, vec, _ = factory._types(dtype)
    ctx_t = factory.neighbour_context(dtype)
    neighbour_test = factory.neighbour_test_func(dtype, periodic)
    kf = kernel_functions(kernel, dim, dtype)
    g_w = factory.pair_gradient_func(kernel, dim, dtype, "mean_h", False, False)
    index = factory.particle_index_func(dtype, True)

    @wp.kernel(enable_backward=False, module="unique")
    def shift(ctx: ctx_t, nf: int, clock: wp.array(dtype=T), U: T, dx: T, rho0: T, x: wp.array(dtype=vec),
              m: wp.array(dtype=T), rho: wp.array(dtype=T), h: wp.array(dtype=T), out: wp.array(dtype=vec)):
        i = index(ctx, wp.tid())
        if i < nf:
            xi = x[i]
            hi = h[i]
            s = vec()
            m0 = vec()
            divr = T(0.0)
            Wdx = kf.W(dx, hi)
            for j in wp.hash_grid_query(ctx.grid, wp.cw_mul(xi, ctx.inv_cell), ctx.query_radius):
                hj = h[j]
                inside, xij, r2 = neighbour_test(ctx, i, j, xi, hi, x[j], hj)
                if inside:
                    r = wp.sqrt(r2)
                    gw, gw_ = g_w(xij, r, hi, hj, vec(), vec())
                    Vj = m[j] / (rho0 + rho[j])
                    q = kf.W(r, T(0.5) * (hi + hj)) / Wdx
                    s = s + (Vj * (T(1.0) + T(0.2) * q * q * q * q)) * gw
                    if wp.static(free_surface):
                        m0 = m0 + Vj * gw
                        divr = divr - Vj * wp.dot(xij, gw)
            d = -(T(4.0) * clock[1] * U * hi) * s
            if wp.static(free_surface):
                if divr < T(dim) - T(0.5):
                    nm = wp.length(m0)
                    if nm > T(0.0):
                        nrm = -m0 / nm
                        d = d - wp.dot(d, nrm) * nrm
            lim = T(0.2) * dx  # never move a particle by more than a fifth of the spacing in one step
            ld = wp.length(d)
            if ld > lim:
                d = d * (lim / ld)
            out[i] = d

    return shift


@functools.cache
def step_kernels(dtype: str, periodic: tuple):
    T, vec, _ = factory._types(dtype)
    P = _params_struct(dtype)
    record_failure = timestep.failure_recorder(dtype)
    pressure = density_funcs(dtype)[0]
    per = tuple(periodic) + (False,) * (3 - len(periodic))

    @wp.func
    def wrap(xn: vec, lo: vec, L: vec):
        if wp.static(per[0]):
            xn[0] = lo[0] + wp.mod(wp.mod(xn[0] - lo[0], L[0]) + L[0], L[0])
        if wp.static(per[1]):
            xn[1] = lo[1] + wp.mod(wp.mod(xn[1] - lo[1], L[1]) + L[1], L[1])
        if wp.static(per[2]):
            xn[2] = lo[2] + wp.mod(wp.mod(xn[2] - lo[2], L[2]) + L[2], L[2])
        return xn

    @wp.kernel(enable_backward=False, module="unique")
    def copy_state(x: wp.array(dtype=vec), v: wp.array(dtype=vec), r: wp.array(dtype=T), xo: wp.array(dtype=vec),
                   vo: wp.array(dtype=vec), ro: wp.array(dtype=T)):
        i = wp.tid()
        xo[i] = x[i]
        vo[i] = v[i]
        ro[i] = r[i]

    @wp.kernel(enable_backward=False, module="unique")
    def shift_positions(x: wp.array(dtype=vec), d: wp.array(dtype=vec), lo: vec, L: vec):
        i = wp.tid()
        x[i] = wrap(x[i] + d[i], lo, L)

    @wp.kernel(enable_backward=False, module="unique")
    def eos(phys: P, rho: wp.array(dtype=T), p: wp.array(dtype=T)):
        i = wp.tid()
        p[i] = pressure(phys, rho[i])  # rho holds rho - rho0

    @wp.kernel(enable_backward=False, module="unique")
    def update(clock: wp.array(dtype=T), cx: T, cv: T, x0: wp.array(dtype=vec), v0: wp.array(dtype=vec),
               r0: wp.array(dtype=T), ux: wp.array(dtype=vec), dv: wp.array(dtype=vec), drho: wp.array(dtype=T),
               lo: vec, L: vec, x: wp.array(dtype=vec), v: wp.array(dtype=vec), rho: wp.array(dtype=T)):
        # x = x0 + cx dt ux, v = v0 + cv dt dv, rho = r0 + cv dt drho (the building block of every integrator)
        i = wp.tid()
        dt = clock[1]
        x[i] = wrap(x0[i] + (cx * dt) * ux[i], lo, L)
        v[i] = v0[i] + (cv * dt) * dv[i]
        rho[i] = r0[i] + cv * dt * drho[i]

    @wp.kernel(enable_backward=False, module="unique")
    def accumulate(clock: wp.array(dtype=T), c: T, ux: wp.array(dtype=vec), dv: wp.array(dtype=vec),
                   drho: wp.array(dtype=T), ax: wp.array(dtype=vec), av: wp.array(dtype=vec), ar: wp.array(dtype=T)):
        i = wp.tid()
        dt = clock[1]
        ax[i] = ax[i] + (c * dt) * ux[i]
        av[i] = av[i] + (c * dt) * dv[i]
        ar[i] = ar[i] + c * dt * drho[i]

    @wp.kernel(enable_backward=False, module="unique")
    def health(nf: int, rho0: T, dom_lo: vec, dom_hi: vec, x: wp.array(dtype=vec), v: wp.array(dtype=vec),
               rho: wp.array(dtype=T), clock: wp.array(dtype=T), counter: wp.array(dtype=wp.int32),
               fail_step: wp.array(dtype=wp.int32), fail_code: wp.array(dtype=wp.int32), fail_time: wp.array(dtype=T),
               fail_value: wp.array(dtype=T)):
        # codes: 1 non-finite position, 2 non-finite velocity, 3 density outside [0.5, 2] rho0,
        # 4 particle left the domain (bounded axes: beyond the walls' extent)
        i = wp.tid()
        if fail_step[i] == 0:
            code = int(0)
            val = rho0 + rho[i]
            if not (wp.isfinite(x[i][0]) and wp.isfinite(x[i][1]) and wp.isfinite(x[i][2])):
                code = 1
                val = x[i][0]
            elif not (wp.isfinite(v[i][0]) and wp.isfinite(v[i][1]) and wp.isfinite(v[i][2])):
                code = 2
                val = v[i][0]
            elif not (rho[i] > T(-0.5) * rho0 and rho[i] < rho0):  # rho in (0.5, 2) rho0
                code = 3
            else:
                xi = x[i]
                for a in range(3):
                    if xi[a] < dom_lo[a] or xi[a] > dom_hi[a]:
                        code = 4
                        val = xi[a]
            record_failure(i, code, val, clock, counter, fail_step, fail_code, fail_time, fail_value)

    return eos, update, accumulate, health, shift_positions, copy_state


FAILURE_FIELDS = {1: ("position", "non-finite"), 2: ("velocity", "non-finite"),
                  3: ("density", "density outside [0.5, 2] rho0"), 4: ("position", "particle left the domain")}


class WCSPHSetup:
    """What a case hands the scheme: fluid and wall particles, physics terms and constants."""

    def __init__(self, dim, fluid_x, fluid_v, rho0, dx, wall_x=None, wall_v=None, box=None, periodic=None,
                 gravity=None, nu=0.0, alpha=0.0, c0=10.0, gamma=7.0, p_bg=0.0, diffusion="none", delta=0.1,
                 no_slip=True, wall_clamp=False, fluid_rho=None, gravity_ramp=0.0, reference=None, shifting=False,
                 free_surface=False, U_ref=1.0, density="continuity", fluid_m=None, variable_h=False):
        self.dim = int(dim)
        self.fluid_x = np.asarray(fluid_x, dtype=np.float64).reshape(-1, self.dim)
        self.fluid_v = np.asarray(fluid_v, dtype=np.float64).reshape(-1, self.dim)
        self.wall_x = (np.zeros((0, self.dim)) if wall_x is None else
                       np.asarray(wall_x, dtype=np.float64).reshape(-1, self.dim))
        self.wall_v = np.zeros_like(self.wall_x) if wall_v is None else np.asarray(wall_v, dtype=np.float64)
        self.rho0, self.dx = float(rho0), float(dx)
        self.fluid_rho = (np.full(len(self.fluid_x), self.rho0) if fluid_rho is None else
                          np.asarray(fluid_rho, dtype=np.float64))
        self.box = None if box is None else np.asarray(box, dtype=np.float64)
        self.periodic = tuple(periodic) if periodic is not None else (False,) * self.dim
        self.gravity = None if gravity is None else np.asarray(gravity, dtype=np.float64)
        self.nu, self.alpha, self.c0, self.gamma, self.p_bg = float(nu), float(alpha), float(c0), float(gamma), \
            float(p_bg)
        check_choice("diffusion", diffusion, ("none", "molteni", "antuono"))
        self.diffusion, self.delta, self.no_slip, self.wall_clamp = diffusion, float(delta), bool(no_slip), \
            bool(wall_clamp)
        self.gravity_ramp = float(gravity_ramp)
        self.reference = reference or {}
        self.shifting, self.free_surface, self.U_ref = bool(shifting), bool(free_surface), float(U_ref)
        check_choice("density", density, ("continuity", "summation"))
        self.density = density
        self.fluid_m = None if fluid_m is None else np.asarray(fluid_m, dtype=np.float64)
        self.variable_h = bool(variable_h)

    def terms(self) -> tuple:
        t = []
        if self.gravity is not None and np.any(self.gravity != 0):
            t.append("gravity")
        if self.nu > 0:
            t.append("laminar_viscosity")
        if self.alpha > 0:
            t.append("artificial_viscosity")
        if self.diffusion != "none":
            t.append(f"diffusion_{self.diffusion}")
        if len(self.wall_x):
            t.append("walls")
            if self.no_slip and self.nu > 0:
                t.append("no_slip")
        if self.shifting:
            t.append("shifting_free_surface" if self.free_surface else "shifting")
        if self.density == "summation":
            t.append("summation_density")
        if self.variable_h:
            t.append("variable_h")
        return tuple(t)


def block(lo, hi, dx, dim):
    """Cell-centred lattice points filling the box [lo, hi] (per-axis)."""
    axes = [np.arange(lo[a] + 0.5 * dx, hi[a] - 1e-9 * dx, dx) for a in range(dim)]
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack([g.ravel() for g in mesh], axis=1)


def walls_around(lo, hi, dx, layers, dim, sides):
    """Wall particles in `layers` rows outside the faces of [lo, hi] named in sides (e.g. 'left','right','bottom',
    'top'), corners included."""
    glo = [lo[a] - (layers * dx if (a == 0 and "left" in sides) or (a == 1 and "bottom" in sides) else 0.0)
           for a in range(dim)]
    ghi = [hi[a] + (layers * dx if (a == 0 and "right" in sides) or (a == 1 and "top" in sides) else 0.0)
           for a in range(dim)]
    pts = block(glo, ghi, dx, dim)
    inside = np.all((pts > np.asarray(lo)[:dim]) & (pts < np.asarray(hi)[:dim]), axis=1)
    return pts[~inside]


# --------------------------------------------------------------------------------------------------- run


def _check_operators(ops: dict, params: dict) -> None:
    div, grad = operator_info(ops["divergence"]), operator_info(ops["pressure_gradient"])
    if not div.exact_constant and not params["allow_pairing"]:
        raise InputError(
            f"divergence operator {div.name!r} is not exact for constants: a uniform velocity would change the "
            f"density (continuity needs the difference form); use 'classic', 'renormalised' or 'lacome_strong', "
            f"or pass allow_pairing=True to run it anyway (recorded in the result)")
    if not grad.conservative and not params["allow_pairing"]:
        raise InputError(
            f"pressure-gradient operator {grad.name!r} is not conservative: momentum would not be conserved; use "
            f"'conservative' (the adjoint of 'classic'), 'renormalised_conservative' or 'lacome', or pass "
            f"allow_pairing=True to run it anyway (recorded in the result)")
    check_choice("integrator", params["integrator"], ("verlet", "predictor_corrector", "rk4"))


def run(case, params: dict, ops: dict) -> RunResult:
    t_wall0 = time.perf_counter()
    init()
    dtype = resolve_dtype(params["dtype"])
    device = resolve_device(params["device"])
    kname = params["kernel"]
    K = get_kernel(kname)
    setup = case.setup(params)
    dim = setup.dim
    T, vec, mat = factory._types(dtype)
    npt = numpy_dtype(dtype)
    nf, nw = len(setup.fluid_x), len(setup.wall_x)
    n = nf + nw
    dx = setup.dx
    hval = float(params["h_factor"]) * dx
    pad = lambda a: np.pad(a, ((0, 0), (0, 3 - a.shape[1])))  # noqa: E731
    xs = np.concatenate([setup.fluid_x, setup.wall_x]) if nw else setup.fluid_x
    vs = np.concatenate([setup.fluid_v, setup.wall_v]) if nw else setup.fluid_v
    x = wp.array(pad(xs).astype(npt), dtype=vec, device=device)
    v = wp.array(pad(vs).astype(npt), dtype=vec, device=device)
    # density deviation rho - rho0 (formed in float64, then stored in the run's dtype)
    rho = wp.array((np.concatenate([setup.fluid_rho, np.full(nw, setup.rho0)]) - setup.rho0).astype(npt), dtype=T,
                   device=device)
    masses = np.full(n, setup.rho0 * dx**dim)
    if setup.fluid_m is not None:
        masses[:nf] = setup.fluid_m
    hs = np.full(n, hval)
    hf = float(params["h_factor"])
    if setup.variable_h:  # h_i = h_factor (m_i / rho_i)^(1/d)
        hs[:nf] = hf * (masses[:nf] / setup.fluid_rho) ** (1.0 / dim)
    m = wp.array(masses.astype(npt), dtype=T, device=device)
    h = wp.array(hs.astype(npt), dtype=T, device=device)
    h_cap = 1.25 * float(hs.max())  # the grid covers R h_cap; h_i is kept below it
    p = wp.zeros(n, dtype=T, device=device)
    wall_v = wp.zeros(n, dtype=vec, device=device)
    terms = setup.terms()
    periodic = tuple(setup.periodic)
    box = setup.box
    lo = vec(*(list(box[:, 0]) + [0.0] * (3 - dim))) if box is not None else vec()
    L = vec(*(list(box[:, 1] - box[:, 0]) + [1.0] * (3 - dim))) if box is not None else vec(1.0, 1.0, 1.0)
    extent = np.stack([xs.min(axis=0) - 4 * hval, xs.max(axis=0) + 4 * hval], axis=1)
    span = xs.max(axis=0) - xs.min(axis=0)
    big = 1e30
    dlo = [xs[:, a].min() - (0.5 * span[a] if nw == 0 else 4 * hval) if not periodic[a] else -big for a in range(dim)]
    dhi = [xs[:, a].max() + (0.5 * span[a] if nw == 0 else 4 * hval) if not periodic[a] else big for a in range(dim)]
    dom_lo = vec(*(dlo + [-big] * (3 - dim)))
    dom_hi = vec(*(dhi + [big] * (3 - dim)))
    grid = NeighbourGrid(x, dim, K.support * (h_cap if setup.variable_h else hval), K.support, box, periodic, dtype,
                         device, extent=extent)
    ctx = grid.context

    phys = _params_struct(dtype)()
    g = np.zeros(3)
    if setup.gravity is not None:
        g[:dim] = setup.gravity
    phys.g = vec(*g)
    phys.nu, phys.alpha, phys.delta, phys.c0 = T(setup.nu), T(setup.alpha), T(setup.delta), T(setup.c0)
    phys.rho0, phys.gamma, phys.p_bg = T(setup.rho0), T(setup.gamma), T(setup.p_bg)
    B_tait = setup.rho0 * setup.c0**2 / setup.gamma  # p = B ((rho/rho0)^gamma - 1) + p_bg
    phys.B = T(B_tait)
    phys.wall_clamp = int(setup.wall_clamp)

    t_c0 = time.perf_counter()
    sd, sp = operator_info(ops["divergence"]), operator_info(ops["pressure_gradient"])
    inter = interaction_kernel(sd.name, sp.name, kname, dim, dtype, periodic, terms)
    eos, update, accumulate, health, shift_positions, copy_state = step_kernels(dtype, periodic)
    partial, choose = timestep.clock_kernels(dtype, "min")
    kernels = [inter, eos, update, accumulate, health, partial, choose, _diag_kernel(dtype)]
    wallk = wall_kernel(kname, dim, dtype, periodic, "gravity" in terms) if nw else None
    needs_B = (sd.needs_correction or sp.needs_correction or "diffusion_antuono" in terms or sd.needs_grad_h
               or sp.needs_grad_h)  # renormalised density gradient and grad h need B
    corr = factory.correction_kernel(kname, dim, periodic, dtype, ordered=True) if needs_B else None
    n_corr = n if (sd.needs_correction or sp.needs_correction or sd.needs_grad_h or sp.needs_grad_h) else nf
    grho = factory.gradient_kernel("renormalised", kname, dim, periodic, dtype, 1, ordered=True) \
        if "diffusion_antuono" in terms else None
    ghk = factory.gradient_kernel("renormalised", kname, dim, periodic, dtype, 1, ordered=True) \
        if (sd.needs_grad_h or sp.needs_grad_h) else None
    shiftk = shifting_kernel(kname, dim, dtype, periodic, setup.free_surface) if setup.shifting else None
    sumk = summation_kernel(kname, dim, dtype, periodic) if setup.density == "summation" else None
    hk = _h_kernel(dtype, dim) if setup.variable_h else None
    for k in kernels + [k for k in (wallk, corr, grho, ghk, shiftk, sumk, hk) if k is not None]:
        wp.load_module(k.module, device=device)
    compile_time = time.perf_counter() - t_c0

    dvw = wp.zeros(n, dtype=vec, device=device)
    drho = wp.zeros(n, dtype=T, device=device)
    bound = wp.zeros(n, dtype=T, device=device)
    B = wp.zeros(n if needs_B else 1, dtype=mat, device=device)
    flag = wp.zeros(n, dtype=wp.int32, device=device)
    grad_rho = wp.zeros(n if grho is not None else 1, dtype=vec, device=device)
    grad_rho2 = wp.zeros((n, 1), dtype=vec, device=device) if grho is not None else None
    grad_h = wp.zeros(n if ghk is not None else 1, dtype=vec, device=device)
    grad_h2 = wp.zeros((n, 1), dtype=vec, device=device) if ghk is not None else None
    no_vec = wp.zeros(1, dtype=vec, device=device)
    det_min, cond_max = T(1e-6), T(1e3)
    nb = timestep.blocks(nf)
    partials = wp.zeros(nb, dtype=T, device=device)
    clock = wp.zeros(3, dtype=T, device=device)
    counter = wp.zeros(1, dtype=wp.int32, device=device)
    fail_step = wp.zeros(nf, dtype=wp.int32, device=device)
    fail_code = wp.zeros(nf, dtype=wp.int32, device=device)
    fail_time = wp.zeros(nf, dtype=T, device=device)
    fail_value = wp.zeros(nf, dtype=T, device=device)
    # integrator storage
    x0, v0, r0 = (wp.zeros(n, dtype=vec, device=device), wp.zeros(n, dtype=vec, device=device),
                  wp.zeros(n, dtype=T, device=device))
    shift_dx = wp.zeros(n, dtype=vec, device=device)
    ax, av, ar = (wp.zeros(n, dtype=vec, device=device), wp.zeros(n, dtype=vec, device=device),
                  wp.zeros(n, dtype=T, device=device))
    # the arrays a step carries over (the rest is scratch, rewritten before it is read) are kept sorted by cell:
    # fluid first, then the walls, each in cell order
    cells = CellOrder(grid, {"x": (x, "vec"), "v": (v, "vec"), "rho": (rho, "scalar"), "m": (m, "scalar"),
                             "h": (h, "scalar"), "p": (p, "scalar"), "wall_v": (wall_v, "vec"), "dv": (dvw, "vec"),
                             "drho": (drho, "scalar"), "bound": (bound, "scalar")}, split=nf)
    chunk = max(1, int(params["diag_every"]))
    reorder_chunks = max(1, int(params["reorder_every"]) // chunk) if int(params["reorder_every"]) > 0 else 0

    def before_chunk(counter: int):
        # on absolute chunk numbers, so that a restart sorts where the uninterrupted run did
        if reorder_chunks and (counter // chunk) % reorder_chunks == 0:
            cells.apply(x)

    cfl = float(params["cfl"])
    t_end = float(params["t_end"])
    ramp = setup.gravity_ramp
    g_full = g.copy()

    def rates():
        """Neighbours, density (summation), h, EOS, walls, corrections, then the fused interaction."""
        grid.build(x)
        if sumk is not None:
            factory.launch_gather(sumk, nf, [ctx, nf, T(setup.rho0), x, m, h, rho], device)
        if hk is not None:
            wp.launch(hk, dim=nf, inputs=[m, rho, T(setup.rho0), T(hf), T(h_cap), h], device=device)
        wp.launch(eos, dim=nf, inputs=[phys, rho, p], device=device)
        if wallk is not None:
            factory.launch_gather(wallk, nw, [ctx, nf, phys, x, v, rho, p, h, wall_v], device)
        if corr is not None or ghk is not None or grho is not None:
            wp.launch(_volume_kernel(dtype), dim=n, inputs=[m, rho, T(setup.rho0), vol], device=device)
        if corr is not None:  # over the walls too only where a pair term reads B_j of a wall neighbour
            factory.launch_gather(corr, n_corr, [ctx, x, vol, h, no_vec, det_min, cond_max, B, flag], device)
        if ghk is not None:
            factory.launch_gather(ghk, n, [ctx, x, vol, h, no_vec, B, h.reshape((n, 1)), grad_h2], device)
            wp.launch(_copy_vec_kernel(dtype), dim=n, inputs=[grad_h2.reshape((n,)), grad_h], device=device)
        if grho is not None:
            # Antuono's term reads grad rho of fluid neighbours only
            factory.launch_gather(grho, nf, [ctx, x, vol, h, no_vec, B, rho.reshape((n, 1)), grad_rho2], device)
            wp.launch(_copy_vec_kernel(dtype), dim=nf, inputs=[grad_rho2.reshape((n,)), grad_rho], device=device)
        factory.launch_gather(inter, nf, [ctx, nf, phys, x, v, rho, m, p, h, grad_h, B, wall_v, grad_rho, dvw, drho,
                                        bound], device)

    vol = wp.zeros(n, dtype=T, device=device)

    t_stop = [t_end]

    def pick_dt():
        wp.launch(partial, dim=nb, inputs=[bound, nf, partials], device=device)
        wp.launch(choose, dim=1, inputs=[partials, nb, T(cfl), T(float(params["dt_max"])), T(1.1), T(t_stop[0]),
                                         clock, counter], device=device)

    def upd(cx, cv, xb, vb, rb, ux, out=(None, None, None)):
        xo, vo, ro = out
        wp.launch(update, dim=nf, inputs=[clock, T(cx), T(cv), xb, vb, rb, ux, dvw, drho, lo, L, xo or x, vo or v,
                                          ro or rho], device=device)

    def save():
        wp.launch(copy_state, dim=n, inputs=[x, v, rho, x0, v0, r0], device=device)  # capturable copy

    integ = params["integrator"]

    def step():
        if integ == "verlet":
            # symplectic position Verlet (the DualSPHysics form): a half step with the last rates, one evaluation
            # at the half step, then u^{n+1} = u^n + dt a_1/2, rho^{n+1} = rho^n + dt drho_1/2,
            # x^{n+1} = x_1/2 + dt/2 u^{n+1}
            pick_dt()
            save()
            upd(0.5, 0.5, x0, v0, r0, v0)
            rates()
            upd(0.0, 1.0, x, v0, r0, v)
            upd(0.5, 0.0, x, v, rho, v)
        elif integ == "predictor_corrector":
            rates()
            pick_dt()
            save()
            upd(0.5, 0.5, x0, v0, r0, v0)
            rates()
            upd(1.0, 1.0, x0, v0, r0, v)
        else:  # classical RK4
            rates()
            pick_dt()
            save()
            wp.launch(copy_state, dim=n, inputs=[x0, v0, r0, ax, av, ar], device=device)
            for c_stage, c_acc in ((0.5, 1.0 / 6.0), (0.5, 1.0 / 3.0), (1.0, 1.0 / 3.0), (None, 1.0 / 6.0)):
                wp.launch(accumulate, dim=nf, inputs=[clock, T(c_acc), v, dvw, drho, ax, av, ar], device=device)
                if c_stage is None:
                    break
                upd(c_stage, c_stage, x0, v0, r0, v)
                rates()
            wp.launch(copy_state, dim=n, inputs=[ax, av, ar, x, v, rho], device=device)
            upd(0.0, 0.0, x, v, rho, v)  # wraps periodic positions
        if shiftk is not None:
            grid.build(x)
            factory.launch_gather(shiftk, nf, [ctx, nf, clock, T(setup.U_ref), T(dx), T(setup.rho0), x, m, rho, h,
                                               shift_dx], device)
            wp.launch(shift_positions, dim=nf, inputs=[x, shift_dx, lo, L], device=device)
        wp.launch(health, dim=nf, inputs=[nf, T(setup.rho0), dom_lo, dom_hi, x, v, rho, clock, counter, fail_step,
                                          fail_code, fail_time, fail_value], device=device)

    def set_gravity(t):
        if ramp > 0 and "gravity" in terms:  # Adami (2012) eq. 13: g ramped over t_damp
            f = 0.5 * (math.sin(math.pi * (min(t / ramp, 1.0) - 0.5)) + 1.0)
            phys.g = vec(*(g_full * f))

    set_gravity(0.0)
    rates()
    fallbacks = int(flag.numpy()[:n].sum()) if corr is not None else 0
    diag = {k: [] for k in ("t", "dt", "mass", "kinetic_energy", "max_velocity", "density_min", "density_max",
                            "momentum_x", "momentum_y", "momentum_z", "front_x")}

    diag_k = _diag_kernel(dtype)
    diag_parts = wp.zeros((timestep.blocks(nf), 9), dtype=wp.float64, device=device)

    def record():
        # reduced on the device in float64 per block of particles; the host reads 9 numbers per block
        wp.launch(diag_k, dim=diag_parts.shape[0], inputs=[nf, x, v, rho, m, diag_parts], device=device)
        P = diag_parts.numpy()
        c = clock.numpy()
        diag["t"].append(float(c[0]))
        diag["dt"].append(float(c[2]))
        diag["mass"].append(math.fsum(P[:, 0]))
        diag["kinetic_energy"].append(0.5 * math.fsum(P[:, 1]))
        diag["max_velocity"].append(float(np.sqrt(P[:, 2].max())))
        diag["density_min"].append(setup.rho0 + float(P[:, 3].min()))
        diag["density_max"].append(setup.rho0 + float(P[:, 4].max()))
        for a, k in enumerate(("momentum_x", "momentum_y", "momentum_z")):
            diag[k].append(math.fsum(P[:, 5 + a]) if a < dim else 0.0)
        diag["front_x"].append(float(P[:, 8].max()))

    def fields_now():
        """The fluid fields in the set-up's particle order."""
        order = cells.order_numpy()
        f = {"x": x.numpy()[:nf, :dim], "velocity": v.numpy()[:nf, :dim], "density_deviation": rho.numpy()[:nf],
             "mass": m.numpy()[:nf], "smoothing_length": h.numpy()[:nf]}
        out = {k: cells.to_user(a.astype(np.float64), order) for k, a in f.items()}
        dev = out.pop("density_deviation")
        out["density"] = setup.rho0 + dev
        # the equation of state of the fields' own density (the device's p is that of the last rate evaluation)
        out["pressure"] = B_tait * np.expm1(setup.gamma * np.log1p(dev / setup.rho0)) + setup.p_bg
        return out

    loop = RunLoop(case.name, "wcsph", ops, params, npt, clock, counter, t_stop,
                   {"x": x, "v": v, "rho_dev": rho, "h": h, "m": m, "dv": dvw, "drho": drho, "bound": bound,
                    "order": cells.order},
                   (fail_step, fail_code, fail_time, fail_value), FAILURE_FIELDS, step, record, fields_now,
                   diag=diag, dt_particle=lambda: np.argmin(bound.numpy()[:nf]), after_restore=set_gravity,
                   before_chunk=before_chunk, particle_id=lambda k: int(cells.order.numpy()[k]),
                   after_chunk=set_gravity, capture=True,
                   capture_key=lambda: tuple(phys.g), device=device)
    res = loop.execute(nf, t_wall0, compile_time, device)
    status = res.status
    passes = (["summation density"] if sumk else []) + (["h from volume"] if hk else []) + ["eos"] + \
        (["walls"] if wallk else []) + (["correction matrix"] if corr else []) + \
        (["grad h"] if ghk else []) + (["density gradient"] if grho else []) + ["interaction"] + \
        (["shifting"] if shiftk else [])
    pairs = int(grid.pair_counts(x, h).numpy()[:nf].astype(np.int64).sum()) if status == "ok" else -1
    res.summary = {"graph_capture": loop.capture, "cell_sorts": cells.sorts, "dim": dim, "terms": list(terms), "passes": passes, "integrator": integ, "pairs": pairs,
                   "wall_particles": nw, "correction_fallbacks": fallbacks, "h": hval, "c0": setup.c0,
                   "allow_pairing": bool(params["allow_pairing"]), "periodic": list(periodic)}
    if status == "ok":
        res.errors = case.errors(res, params)
    loop.finish(res)
    return res


@functools.cache
def summation_kernel(kernel: str, dim: int, dtype: str, periodic: tuple):
    """rho_i = sum_j m_j W_ij over every neighbour, self included (fluid particles; walls keep theirs)."""
    T, vec, _ = factory._types(dtype)
    ctx_t = factory.neighbour_context(dtype)
    neighbour_test = factory.neighbour_test_func(dtype, periodic)
    kf = kernel_functions(kernel, dim, dtype)
    index = factory.particle_index_func(dtype, True)

    @wp.kernel(enable_backward=False, module="unique")
    def summation(ctx: ctx_t, nf: int, rho0: T, x: wp.array(dtype=vec), m: wp.array(dtype=T), h: wp.array(dtype=T),
                  rho: wp.array(dtype=T)):
        i = index(ctx, wp.tid())
        if i < nf:
            xi = x[i]
            hi = h[i]
            s = m[i] * kf.W(T(0.0), hi)
            for j in wp.hash_grid_query(ctx.grid, wp.cw_mul(xi, ctx.inv_cell), ctx.query_radius):
                hj = h[j]
                inside, xij, r2 = neighbour_test(ctx, i, j, xi, hi, x[j], hj)
                if inside:
                    s = s + m[j] * kf.W(wp.sqrt(r2), T(0.5) * (hi + hj))
            rho[i] = s - rho0  # stored as the deviation

    return summation


@functools.cache
def _diag_kernel(dtype: str):
    """Per block of fluid particles, in float64: mass, sum m|u|^2, max |u|^2, min and max rho, momentum (3),
    max x (the front)."""
    T, vec, _ = factory._types(dtype)
    F = wp.float64
    BLOCK = timestep.BLOCK

    @wp.kernel(enable_backward=False, module="unique")
    def diag_partial(nf: int, x: wp.array(dtype=vec), v: wp.array(dtype=vec), rho: wp.array(dtype=T),
                     m: wp.array(dtype=T), out: wp.array2d(dtype=wp.float64)):
        b = wp.tid()
        start = b * BLOCK
        end = wp.min(start + BLOCK, nf)
        mass = F(0.0)
        ke = F(0.0)
        vmax = F(0.0)
        rmin = F(1.0e300)
        rmax = F(-1.0e300)
        px = F(0.0)
        py = F(0.0)
        pz = F(0.0)
        front = F(-1.0e300)
        for k in range(start, end):
            mk = F(m[k])
            vk = v[k]
            vx = F(vk[0])
            vy = F(vk[1])
            vz = F(vk[2])
            v2 = vx * vx + vy * vy + vz * vz
            rk = F(rho[k])
            mass += mk
            ke += mk * v2
            vmax = wp.max(vmax, v2)
            rmin = wp.min(rmin, rk)
            rmax = wp.max(rmax, rk)
            px += mk * vx
            py += mk * vy
            pz += mk * vz
            front = wp.max(front, F(x[k][0]))
        out[b, 0] = mass
        out[b, 1] = ke
        out[b, 2] = vmax
        out[b, 3] = rmin
        out[b, 4] = rmax
        out[b, 5] = px
        out[b, 6] = py
        out[b, 7] = pz
        out[b, 8] = front

    return diag_partial


@functools.cache
def _h_kernel(dtype: str, dim: int):
    T = factory._types(dtype)[0]

    @wp.kernel(enable_backward=False, module="unique")
    def h_from_volume(m: wp.array(dtype=T), rho: wp.array(dtype=T), rho0: T, hf: T, h_cap: T, h: wp.array(dtype=T)):
        i = wp.tid()
        h[i] = wp.min(hf * wp.pow(m[i] / (rho0 + rho[i]), T(1.0) / T(dim)), h_cap)

    return h_from_volume


@functools.cache
def _copy_vec_kernel(dtype: str):
    vec = factory._types(dtype)[1]

    @wp.kernel(enable_backward=False, module="unique")
    def copy_vec(a: wp.array(dtype=vec), out: wp.array(dtype=vec)):
        i = wp.tid()
        out[i] = a[i]

    return copy_vec


@functools.cache
def _volume_kernel(dtype: str):
    T = factory._types(dtype)[0]

    @wp.kernel(enable_backward=False, module="unique")
    def volume(m: wp.array(dtype=T), rho: wp.array(dtype=T), rho0: T, out: wp.array(dtype=T)):
        i = wp.tid()
        out[i] = m[i] / (rho0 + rho[i])

    return volume


def _check_params(ops, params):
    check_support(float(params["h_factor"]), 1.0, get_kernel(params["kernel"]).support, "every particle")
    _check_operators(ops, params)


SCHEME = SchemeSpec(
    name="wcsph",
    summary="weakly-compressible SPH (Tait EOS, continuity, delta-SPH, Adami walls), SPH-Flow style",
    slots={"divergence": ("classic", "velocity divergence of the continuity equation"),
           "pressure_gradient": ("conservative", "pressure gradient of the momentum equation")},
    check_operators=_check_params,
    run=run,
    primary_slot="pressure_gradient",
    params={
        "kernel": ("wendland_c2", "smoothing kernel"),
        "h_factor": (1.3, "smoothing length / dx"),
        "integrator": ("verlet", "verlet (symplectic position Verlet), predictor_corrector or rk4"),
        "cfl": (0.25, "dt = cfl * min_i min(h/(c0+|u|), sqrt(h/|a|), 0.5 h^2/nu)"),
        "dt_max": (1.0, "largest time step"),
        "dt_min": (1e-12, "a smaller time step before t_end is a failure"),
        "max_steps": (0, "stop after this many steps (0: run to t_end)"),
        "diag_every": (20, "steps between diagnostics and health checks"),
        "reorder_every": (100, "steps between physical sorts of the particle arrays by grid cell (rounded to whole "
                               "diag_every chunks; 0: never)"),
        "allow_pairing": (False, "run an operator pairing the scheme would refuse (recorded in the result)"),
    },
)
