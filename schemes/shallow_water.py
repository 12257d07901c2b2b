# NOTE: no `from __future__ import annotations` here: Warp must evaluate kernel annotations.
"""Well-balanced SPH-finite-volume scheme for the 1-D shallow-water equations (theory.md §4.2-4.3).

    dt h + dx(hu) = 0,        dt(hu) + dx(hu^2 + g h^2/2) = -g h dx Z

Weighted particles (Vila): d(w_i U_i)/dt = -w_i sum_j w_j 2 G_ij dW_ij + w_i S_i, with dW_ij the
antisymmetric pair gradient of the `flux` operator (its declared ``flux_pair``) and a numerical flux
G_ij between the pair:

* form "wb_x" (H = h + Z, X = h/H): mass diffusion on H, momentum flux hu^2 + g/2 X_ij H_ij^2 with the
  pressure written pairwise, g/2 X_ij (H_ij^2 - H_i^2), so that it cancels the source g/2 H_i^2 sum 2 X_ij
  dW_ij term by term: the lake at rest is exact for any positions, weights and smoothing lengths, and
  mass is conserved exactly (antisymmetric pairs). Rusanov flux.
* form "hydrostatic": the pairwise hydrostatic reconstruction (Audusse et al. 2004 adapted to pairs):
  Z* = max(Z_i, Z_j), h*_i = max(0, H_i - Z*), momentum in difference form. Exact at rest including
  emerged bumps, positive depths under dt sum_j 2 w_j |dW_ij| lambda_ij <= 1 (forward Euler). Rusanov or HLL.

First order, or second order with MUSCL reconstruction of (H, q) at the pair midpoint (minmod limiter on
the `reconstruction` operator's gradient) and SSP-RK2. Particles fixed (Eulerian) or moving with the flow
(Lagrangian, v0 = u, weights dw_i/dt = w_i sum_j w_j (u_j - u_i) dW_ij). Boundaries by mirror ghost
particles: walls (q -> -q), inflow discharge, outflow depth, transmissive; or periodic. dt adapts to the
pair spectral radius, reduced on the device (no atomics, no host synchronisation inside a chunk).
"""

import functools
import time

import numpy as np
import warp as wp


from warp_sph import factory, timestep
from warp_sph.config import init, numpy_dtype, resolve_device, resolve_dtype, warp_dtype
from warp_sph.errors import InputError, check_choice, check_support
from warp_sph.kernels import get_kernel
from warp_sph.neighbours import NeighbourGrid
from warp_sph.registry import operator_info
from warp_sph.runloop import RunLoop
from warp_sph.simulation import RunResult, SchemeSpec

GHOST_WALL, GHOST_COPY, GHOST_INFLOW, GHOST_OUTFLOW = 0, 1, 2, 3
BOUNDARIES = {"wall": GHOST_WALL, "transmissive": GHOST_COPY, "inflow": GHOST_INFLOW, "outflow": GHOST_OUTFLOW}


# ----------------------------------------------------------------------------------------- kernels


@functools.cache
def rates_kernel(operator: str, kernel: str, dtype: str, periodic: bool, form: str, flux: str, order: int,
                 lagrangian: bool):
    """Per fluid particle: d(w h)/dt, d(w q)/dt, dw/dt and the spectral radius rho_i = sum_j 2 w_j |dW_ij| lambda_ij."""
    spec = operator_info(operator)
    T, vec, mat = factory._types(dtype)
    grad_l = spec.needs_grad_h
    inputs = factory.particle_inputs_func(dtype, grad_l, spec.needs_correction)
    ctx_t, neighbour_test, pair_gradients = factory._loop_parts(kernel, 1, dtype, (periodic,), spec.pair_gradient,
                                                                grad_l, True)
    flux_pair = spec.flux_pair
    hll = flux == "hll"
    muscl = order == 2
    wbx = form == "wb_x"
    half = T(0.5)
    two = T(2.0)
    zero = T(0.0)

    @wp.func
    def minmod(a: T, b: T):
        r = zero
        if a * b > zero:
            if wp.abs(a) < wp.abs(b):
                r = a
            else:
                r = b
        return r

    @wp.func
    def velocity(h: T, q: T, h_dry: T):
        u = zero
        if h > h_dry:
            u = q / h
        return u

    @wp.func
    def particle_state(h: T, q: T, Z: T, h_dry: T):
        # surface H = h + Z, depth fraction X = h / H (0 where dry), velocity u, and the particles' own velocity
        # v0 (u when they move with the flow, 0 on fixed particles)
        H = h + Z
        X = zero
        if H > zero:
            X = h / H
        u = velocity(h, q, h_dry)
        v0 = zero
        if wp.static(lagrangian):
            v0 = u
        return H, X, u, v0

    @wp.func
    def normal_flux(hL: T, qL: T, uL: T, hR: T, qR: T, uR: T, n: T, g: T):
        # 1-D normal numerical flux along n = +-1 of U = (h, q), F = (q, qu + g h^2/2); returns (Gh, Gq, lambda)
        cL = wp.sqrt(g * hL)
        cR = wp.sqrt(g * hR)
        FhL = qL * n
        FhR = qR * n
        FqL = (qL * uL + half * g * hL * hL) * n
        FqR = (qR * uR + half * g * hR * hR) * n
        lam = wp.max(wp.abs(uL) + cL, wp.abs(uR) + cR)
        Gh = half * (FhL + FhR) - half * lam * (hR - hL)
        Gq = half * (FqL + FqR) - half * lam * (qR - qL)
        if wp.static(hll):
            sL = wp.min(wp.min(uL * n - cL, uR * n - cR), zero)
            sR = wp.max(wp.max(uL * n + cL, uR * n + cR), zero)
            if sR - sL > zero:
                Gh = (sR * FhL - sL * FhR + sL * sR * (hR - hL)) / (sR - sL)
                Gq = (sR * FqL - sL * FqR + sL * sR * (qR - qL)) / (sR - sL)
            lam = wp.max(sR, -sL)
        return Gh, Gq, lam

    @wp.kernel(enable_backward=False, module="unique")
    def rates(ctx: ctx_t, nf: int, x: wp.array(dtype=vec), w: wp.array(dtype=T), ell: wp.array(dtype=T),
              grad_ell: wp.array(dtype=vec), B: wp.array(dtype=mat), Z: wp.array(dtype=T), h: wp.array(dtype=T),
              q: wp.array(dtype=T), slope: wp.array(dtype=vec), g: T, h_dry: T,
              dm: wp.array(dtype=T), dp: wp.array(dtype=T), dw: wp.array(dtype=T), rho: wp.array(dtype=T)):
        i = wp.hash_grid_point_id(ctx.grid, wp.tid() + ctx.offset)
        if i < nf:
            xi = x[i]
            li = ell[i]
            hi = h[i]
            qi = q[i]
            Zi = Z[i]
            Hi, Xi, ui, v0i = particle_state(hi, qi, Zi, h_dry)
            gli, Bi = inputs(grad_ell, B, i)
            si = vec()
            if wp.static(muscl):
                si = slope[i]
            am = zero
            ap = zero
            aw = zero
            arho = zero
            for j in wp.hash_grid_query(ctx.grid, wp.cw_mul(xi, ctx.inv_cell), ctx.query_radius):
                lj = ell[j]
                inside, xij, r2 = neighbour_test(ctx, i, j, xi, li, x[j], lj)
                if inside:
                    glj, Bj = inputs(grad_ell, B, j)
                    gi, gj = pair_gradients(xij, wp.sqrt(r2), li, lj, gli, glj)
                    pv = flux_pair(gi, gj, Bi, Bj)[0]
                    a = wp.abs(pv)
                    n = wp.sign(pv)
                    hj = h[j]
                    qj = q[j]
                    Zj = Z[j]
                    Hj, Xj, uj, v0j = particle_state(hj, qj, Zj, h_dry)
                    # states at the pair interface (MUSCL: H and q reconstructed at the midpoint)
                    HL = Hi
                    HR = Hj
                    qL = qi
                    qR = qj
                    if wp.static(muscl):
                        d = -xij[0]  # x_j - x_i (minimum image)
                        sj = slope[j]
                        HL = Hi + half * minmod(si[0] * d, Hj - Hi)
                        HR = Hj - half * minmod(sj[0] * d, Hj - Hi)
                        qL = qi + half * minmod(si[1] * d, qj - qi)
                        qR = qj - half * minmod(sj[1] * d, qj - qi)
                    wj = w[j]
                    if wp.static(wbx):
                        hL = Xi * HL
                        hR = Xj * HR
                        uL = velocity(hL, qL, h_dry)
                        uR = velocity(hR, qR, h_dry)
                        qhL = qL - v0i * hL
                        qhR = qR - v0j * hR
                        lam = wp.max(wp.abs(uL - v0i) + wp.sqrt(g * wp.max(hL, zero)),
                                     wp.abs(uR - v0j) + wp.sqrt(g * wp.max(hR, zero)))
                        Gh = half * (qhL + qhR) * n - half * lam * (HR - HL)
                        Gq = half * (qhL * uL + qhR * uR) * n - half * lam * (qR - qL)
                        Hij = half * (Hi + Hj)
                        Xij = half * (Xi + Xj)
                        press = half * g * Xij * (Hij * Hij - Hi * Hi) * n
                        am = am - two * wj * a * Gh
                        ap = ap - two * wj * a * (Gq + press)
                        arho = arho + two * wj * a * lam
                    else:
                        hLc = wp.max(HL - Zi, zero)
                        Zs = wp.max(Zi, Zj)
                        hsL = wp.max(HL - Zs, zero)
                        hsR = wp.max(HR - Zs, zero)
                        uL = velocity(wp.max(HL - Zi, zero), qL, h_dry)
                        uR = velocity(wp.max(HR - Zj, zero), qR, h_dry)
                        Gh, Gq, lam = normal_flux(hsL, hsL * uL, uL, hsR, hsR * uR, uR, n, g)
                        Fqi = (qi * ui + half * g * hi * hi) * n
                        am = am - two * wj * a * Gh
                        ap = ap - two * wj * a * (Gq + half * g * (hLc * hLc - hsL * hsL) * n - Fqi)
                        arho = arho + two * wj * a * lam
                    if wp.static(lagrangian):
                        aw = aw + wj * (v0j - v0i) * pv
            # (wb_x: the source g/2 H_i^2 sum_j w_j 2 X_ij dW_ij is folded into the pairwise pressure term)
            wi = w[i]
            dm[i] = wi * am
            dp[i] = wi * ap
            dw[i] = wi * aw
            rho[i] = arho

    return rates


@functools.cache
def step_kernels(dtype: str):
    T, vec, mat = factory._types(dtype)
    record_failure = timestep.failure_recorder(dtype)

    @wp.kernel(enable_backward=False, module="unique")
    def advance(clock: wp.array(dtype=T), a: T, b: T, m0: wp.array(dtype=T), p0: wp.array(dtype=T),
                w0: wp.array(dtype=T), x0: wp.array(dtype=vec), m: wp.array(dtype=T), p: wp.array(dtype=T),
                w: wp.array(dtype=T), x: wp.array(dtype=vec), dm: wp.array(dtype=T), dp: wp.array(dtype=T),
                dw: wp.array(dtype=T), h: wp.array(dtype=T), q: wp.array(dtype=T), lagrangian: int, h_dry: T,
                mo: wp.array(dtype=T), po: wp.array(dtype=T), wo: wp.array(dtype=T), xo: wp.array(dtype=vec)):
        # U_out = a U0 + b (U + dt L(U)): Euler (a=0, b=1) and the SSP-RK2 second stage (a=b=1/2)
        i = wp.tid()
        dt = clock[1]
        mn = a * m0[i] + b * (m[i] + dt * dm[i])
        pn = a * p0[i] + b * (p[i] + dt * dp[i])
        wn = w[i]
        xn = x[i]
        if lagrangian != 0:
            wn = a * w0[i] + b * (w[i] + dt * dw[i])
            u = T(0.0)
            if h[i] > h_dry:
                u = q[i] / h[i]
            xn = a * x0[i] + b * (x[i] + vec(dt * u, T(0.0), T(0.0)))
        mo[i] = mn
        po[i] = pn
        wo[i] = wn
        xo[i] = xn
        hn = mn / wn
        qn = pn / wn
        if hn <= h_dry:
            qn = T(0.0)
        h[i] = hn
        q[i] = qn

    @wp.kernel(enable_backward=False, module="unique")
    def save_state(m: wp.array(dtype=T), p: wp.array(dtype=T), w: wp.array(dtype=T), x: wp.array(dtype=vec),
                   m0: wp.array(dtype=T), p0: wp.array(dtype=T), w0: wp.array(dtype=T), x0: wp.array(dtype=vec)):
        i = wp.tid()
        m0[i] = m[i]
        p0[i] = p[i]
        w0[i] = w[i]
        x0[i] = x[i]

    @wp.kernel(enable_backward=False, module="unique")
    def ghosts(nf: int, mother: wp.array(dtype=wp.int32), kind: wp.array(dtype=wp.int32),
               mirror: wp.array(dtype=T), value: wp.array(dtype=T), x: wp.array(dtype=vec), Z: wp.array(dtype=T),
               h: wp.array(dtype=T), q: wp.array(dtype=T), w: wp.array(dtype=T), grav: T):
        # ghost g copies its mother: wall (q -> -q), transmissive, inflow (q = value), outflow (h = value
        # while the outflow is subcritical, |u| < sqrt(g h); transmissive once it is supercritical)
        g = wp.tid()
        k = nf + g
        m = mother[g]
        xm = x[m]
        x[k] = vec(T(2.0) * mirror[g] - xm[0], T(0.0), T(0.0))
        w[k] = w[m]
        Z[k] = Z[m]
        hk = h[m]
        qk = q[m]
        c = kind[g]
        if c == 0:
            qk = -qk
        if c == 2:
            qk = value[g]
        if c == 3:
            if hk <= T(0.0) or qk * qk < grav * hk * hk * hk:
                hk = value[g]
        h[k] = hk
        q[k] = qk

    @wp.kernel(enable_backward=False, module="unique")
    def ghost_slopes(nf: int, mother: wp.array(dtype=wp.int32), kind: wp.array(dtype=wp.int32),
                     slope: wp.array(dtype=vec)):
        # MUSCL slopes of the ghosts mirror their mother's: at a wall H is even and q odd about the wall, so
        # dH/dx flips and dq/dx does not (the pair fluxes through the wall then cancel); other ghosts: flat
        g = wp.tid()
        s = slope[mother[g]]
        out = vec()
        if kind[g] == 0:
            out = vec(-s[0], s[1], T(0.0))
        slope[nf + g] = out

    @wp.kernel(enable_backward=False, module="unique")
    def ghost_geometry(nf: int, mother: wp.array(dtype=wp.int32), grad_ell: wp.array(dtype=vec),
                       B: wp.array(dtype=mat), with_grad_ell: int, with_B: int):
        # ghosts are mirror images: grad ell flips, the (1-D, scalar) correction is the mother's. A gather over
        # the ghost's own, truncated neighbourhood would break the mirror symmetry that makes wall fluxes cancel
        g = wp.tid()
        m = mother[g]
        if with_grad_ell != 0:
            grad_ell[nf + g] = -grad_ell[m]
        if with_B != 0:
            B[nf + g] = B[m]

    @wp.kernel(enable_backward=False, module="unique")
    def health(h: wp.array(dtype=T), q: wp.array(dtype=T), w: wp.array(dtype=T), clock: wp.array(dtype=T),
               counter: wp.array(dtype=wp.int32), fail_step: wp.array(dtype=wp.int32),
               fail_code: wp.array(dtype=wp.int32), fail_time: wp.array(dtype=T), fail_value: wp.array(dtype=T)):
        # after every step: the first step at which particle i went bad (0 ok; codes 1 non-finite depth,
        # 2 non-finite discharge, 3 negative depth, 4 non-positive weight), its time and value
        i = wp.tid()
        if fail_step[i] == 0:
            code = int(0)
            v = h[i]
            if not wp.isfinite(h[i]):
                code = 1
            elif not wp.isfinite(q[i]):
                code = 2
                v = q[i]
            elif h[i] < T(0.0):
                code = 3
            elif w[i] <= T(0.0):
                code = 4
                v = w[i]
            record_failure(i, code, v, clock, counter, fail_step, fail_code, fail_time, fail_value)

    return advance, ghosts, ghost_slopes, ghost_geometry, health, save_state


FAILURE_FIELDS = {1: ("depth", "non-finite"), 2: ("discharge", "non-finite"), 3: ("depth", "negative depth"),
                  4: ("weight", "non-positive weight")}


# ------------------------------------------------------------------------------------------- set-up


class ShallowWaterSetup:
    """What a case hands the scheme: particles, bathymetry, initial state, boundaries, references."""

    def __init__(self, x, w, ell, Z, h, q, domain, left="wall", right="wall", left_value=0.0, right_value=0.0,
                 periodic=False, bathymetry=None, H0=None):
        if bathymetry is not None:
            bathymetry = as_bathymetry(bathymetry)
        if Z is None:
            if bathymetry is None:
                raise InputError("give the bed either at the particles (Z) or as bathymetry (function or samples)")
            Z = bathymetry(np.asarray(x, dtype=np.float64))
        self.x, self.w, self.ell, self.Z, self.h, self.q = (np.asarray(a, dtype=np.float64) for a in
                                                            (x, w, ell, Z, h, q))
        self.domain = tuple(float(v) for v in domain)
        self.left, self.right = left, right
        self.left_value, self.right_value = float(left_value), float(right_value)
        self.periodic = bool(periodic)
        self.bathymetry = bathymetry  # callable Z(x) (numpy), used by moving particles
        self.H0 = H0
        for side in (left, right):
            if side not in BOUNDARIES:
                raise InputError(f"unknown boundary {side!r}; use one of {sorted(BOUNDARIES)} (or periodic=True)")
        if np.any(self.h < 0):
            raise InputError("initial depth must be >= 0 everywhere")
        if np.any(self.Z < 0) :
            raise InputError("bathymetry must be >= 0 (shift the datum so that Z >= 0, theory.md §4.3)")


def as_bathymetry(spec):
    """A bed Z(x) from a function of x (numpy in, numpy out) or from samples (x_k, Z_k), linearly interpolated."""
    if callable(spec):
        return spec
    try:
        xs, zs = (np.asarray(a, dtype=np.float64) for a in spec)
    except (TypeError, ValueError):
        raise InputError("bathymetry must be a function Z(x) or samples (x_k, Z_k)") from None
    if xs.ndim != 1 or xs.shape != zs.shape or xs.size < 2 or np.any(np.diff(xs) <= 0):
        raise InputError("bathymetry samples need matching 1-D arrays x_k (strictly increasing, >= 2) and Z_k")
    if not np.all(np.isfinite(zs)):
        raise InputError("bathymetry samples contain non-finite values")
    return lambda x: np.interp(np.asarray(x, dtype=np.float64), xs, zs)


def particle_line(lo: float, hi: float, dx: float, jitter: float = 0.0, h_factor: float = 1.3,
                  h_variation: float = 0.0, seed: int = 0):
    """Cell-centred 1-D particles on [lo, hi] with jitter (fraction of dx), Voronoi weights and per-particle
    smoothing lengths h_factor * dx * (1 + h_variation U(-1, 1))."""
    if not dx > 0 or not hi > lo:
        raise InputError("need dx > 0 and hi > lo")
    n = int(round((hi - lo) / dx))
    if n < 4:
        raise InputError(f"dx = {dx} leaves {n} particles on [{lo}, {hi}]; use a smaller dx")
    if not 0 <= jitter < 0.5:
        raise InputError(f"jitter must be in [0, 0.5) of dx; got {jitter}")
    if not 0 <= h_variation < 0.9:
        raise InputError(f"h_variation must be in [0, 0.9); got {h_variation}")
    d = (hi - lo) / n
    rng = np.random.default_rng(seed)
    x = lo + (np.arange(n) + 0.5) * d + rng.uniform(-jitter, jitter, n) * d
    x = np.sort(x)
    edges = np.concatenate([[lo], 0.5 * (x[1:] + x[:-1]), [hi]])
    w = np.diff(edges)
    ell = h_factor * d * (1.0 + h_variation * rng.uniform(-1.0, 1.0, n))
    return x, w, ell


# ---------------------------------------------------------------------------------------------- run


def _check_operators(ops: dict, params: dict) -> None:
    check_support(float(params["h_factor"]), 1.0, get_kernel(params["kernel"]).support, "every particle")
    for slot in ("flux",):
        spec = operator_info(ops[slot])
        if spec.flux_pair is None:
            hint = f"; use its adjoint {spec.adjoint!r}" if spec.adjoint and operator_info(spec.adjoint).flux_pair \
                else "; use 'conservative', 'renormalised_conservative' or 'lacome'"
            raise InputError(
                f"operator {spec.name!r} cannot serve as the flux operator of the shallow-water scheme: it is not "
                f"conservative and declares no antisymmetric pair gradient dW_ij, so the pair fluxes would not "
                f"cancel and mass would not be conserved{hint}")
    rec = operator_info(ops["reconstruction"])
    if rec.needs_grad_h:
        raise InputError(f"reconstruction operator {rec.name!r} needs grad h; use 'renormalised' or 'classic'")
    if params["form"] == "auto" and params["lagrangian"]:
        params["form"] = "wb_x"
    if params["flux_function"] == "hll" and params["form"] == "wb_x":
        raise InputError("flux_function='hll' with form='wb_x': the HLL flux-difference term does not vanish at "
                         "rest in the H/X form, which would break the exact lake at rest; use form='hydrostatic' "
                         "for HLL, or the Rusanov flux with wb_x")
    if params["form"] == "hydrostatic" and params["lagrangian"]:
        raise InputError("form='hydrostatic' is written for fixed (Eulerian) particles; use form='wb_x' with "
                         "lagrangian=True")
    check_choice("form", params["form"], ("auto", "wb_x", "hydrostatic"))
    check_choice("flux_function", params["flux_function"], ("rusanov", "hll"))
    check_choice("order", params["order"], (1, 2))


def run(case, params: dict, ops: dict) -> RunResult:
    t_wall0 = time.perf_counter()
    init()
    dtype = resolve_dtype(params["dtype"])
    device = resolve_device(params["device"])
    get_kernel(params["kernel"])
    setup = case.setup(params)
    form = params["form"]
    if form == "auto":  # wet/dry needs the hydrostatic reconstruction
        form = "hydrostatic" if (setup.h.min() <= float(params["h_dry"]) or params["flux_function"] == "hll") \
            else "wb_x"
    if bool(params["lagrangian"]) and np.ptp(setup.Z) > 0:
        raise InputError("lagrangian=True over a varying bed is not supported (the bed would have to be re-sampled "
                         "at the moving particles each step); use lagrangian=False")
    T, vec, mat = factory._types(dtype)
    npt = numpy_dtype(dtype)
    g = float(params["g"])
    h_dry = float(params["h_dry"])
    order = int(params["order"])
    lagrangian = bool(params["lagrangian"])
    spec = operator_info(ops["flux"])
    support = get_kernel(params["kernel"]).support
    nf = setup.x.size

    # ghosts: mirror images of the fluid particles within reach of each non-periodic end
    reach = 1.05 * support * float(setup.ell.max())
    if lagrangian:
        reach *= 2.0
    mother, kind, mirror, value = [], [], [], []
    if not setup.periodic:
        lo, hi = setup.domain
        for side, wall, sel, val in (("left", lo, np.nonzero(setup.x - lo < reach)[0], setup.left_value),
                                     ("right", hi, np.nonzero(hi - setup.x < reach)[0], setup.right_value)):
            k = BOUNDARIES[getattr(setup, side)]
            for m in sel:
                mother.append(m)
                kind.append(k)
                mirror.append(wall)
                value.append(val)
    ng = len(mother)
    n = nf + ng
    pad = lambda a: np.concatenate([a, np.zeros(ng)]) if ng else a  # noqa: E731
    x3 = np.zeros((n, 3))
    x3[:nf, 0] = setup.x
    if ng:
        x3[nf:, 0] = 2 * np.asarray(mirror) - setup.x[mother]
    ell = np.concatenate([setup.ell, setup.ell[mother]]) if ng else setup.ell
    arr = lambda a, dt=T: wp.array(np.asarray(a).astype(npt) if dt in (T, vec) else a, dtype=dt, device=device)  # noqa
    x = arr(x3, vec)
    w = arr(pad(setup.w))
    ellw = arr(ell)
    Z = arr(pad(setup.Z))
    h = arr(pad(setup.h))
    q = arr(pad(setup.q))
    m = arr(pad(setup.w * setup.h))
    p = arr(pad(setup.w * setup.q))
    mother_w = wp.array(np.asarray(mother, dtype=np.int32), dtype=wp.int32, device=device)
    kind_w = wp.array(np.asarray(kind, dtype=np.int32), dtype=wp.int32, device=device)
    mirror_w = arr(np.asarray(mirror, dtype=np.float64))
    value_w = arr(np.asarray(value, dtype=np.float64))

    box = [setup.domain] if setup.periodic else None
    extent = np.array([[x3[:, 0].min() - reach, x3[:, 0].max() + reach]])
    grid = NeighbourGrid(x, 1, support * float(ell.max()), support, box, (setup.periodic,), dtype, device,
                         extent=extent)
    advance, ghosts, ghost_slopes, ghost_geometry, health, save_state = step_kernels(dtype)
    partial_max, choose_dt = timestep.clock_kernels(dtype, "max")
    t_compile0 = time.perf_counter()
    kern = rates_kernel(spec.name, params["kernel"], dtype, setup.periodic, form, params["flux_function"], order,
                        lagrangian)
    for k in (kern, partial_max, choose_dt, advance, ghosts, ghost_slopes, ghost_geometry, health, save_state):
        wp.load_module(k.module, device=device)
    rec = operator_info(ops["reconstruction"])
    rec_kernel = None
    if order == 2:
        rec_kernel = factory.gradient_kernel(rec.name, params["kernel"], 1, (setup.periodic,), dtype, 2)
        wp.load_module(rec_kernel.module, device=device)
    corr = None
    ghop = operator_info(params["grad_h_operator"])
    if spec.needs_correction or (order == 2 and rec.needs_correction) or (spec.needs_grad_h and ghop.needs_correction):
        corr = factory.correction_kernel(params["kernel"], 1, (setup.periodic,), dtype, "mean_h", False)
        wp.load_module(corr.module, device=device)
    gl_kernel = None
    if spec.needs_grad_h:
        gl_kernel = factory.gradient_kernel(params["grad_h_operator"], params["kernel"], 1, (setup.periodic,), dtype, 1)
        wp.load_module(gl_kernel.module, device=device)
    compile_time = time.perf_counter() - t_compile0

    zeros = lambda dt=T: wp.zeros(n, dtype=dt, device=device)  # noqa: E731
    B = wp.zeros(n if corr is not None else 1, dtype=mat, device=device)
    B_rec = B
    flag = wp.zeros(n, dtype=wp.int32, device=device)
    grad_ell = wp.zeros(n if gl_kernel is not None else 1, dtype=vec, device=device)
    grad_ell2 = wp.zeros((n, 1), dtype=vec, device=device) if gl_kernel is not None else None
    slope2 = wp.zeros((n, 2), dtype=vec, device=device) if order == 2 else None
    slope = wp.zeros(n if order == 2 else 1, dtype=vec, device=device)
    Hq = wp.zeros((n, 2), dtype=T, device=device) if order == 2 else None
    dm, dp, dw, rho = zeros(), zeros(), zeros(), zeros()
    m0, p0, w0, x0 = zeros(), zeros(), zeros(), zeros(vec)
    nb = timestep.blocks(nf)
    partials = wp.zeros(nb, dtype=T, device=device)
    clock = wp.zeros(3, dtype=T, device=device)
    counter = wp.zeros(1, dtype=wp.int32, device=device)
    fail_step = wp.zeros(nf, dtype=wp.int32, device=device)
    fail_code = wp.zeros(nf, dtype=wp.int32, device=device)
    fail_time = wp.zeros(nf, dtype=T, device=device)
    fail_value = wp.zeros(nf, dtype=T, device=device)
    ctx = grid.context
    t_end = float(params["t_end"])
    cfl = float(params["cfl"]) if params["cfl"] else (0.9 if order == 1 else 0.45)
    dt_max = float(params["dt_max"])
    det_min, cond_max = T(1e-6), T(1e3)
    Hq_kernel = _pack_Hq_kernel(dtype) if order == 2 else None
    no_vec = wp.zeros(1, dtype=vec, device=device)

    def geometry():
        # neighbours, correction matrices and grad ell for the current positions
        if ng:
            wp.launch(ghosts, dim=ng, inputs=[nf, mother_w, kind_w, mirror_w, value_w, x, Z, h, q, w, T(g)],
                      device=device)
        grid.build(x)
        if corr is not None:
            factory.launch_gather(corr, n, [ctx, x, w, ellw, no_vec, det_min, cond_max, B, flag], device)
        if gl_kernel is not None:
            factory.launch_gather(gl_kernel, n, [ctx, x, w, ellw, no_vec, B, ellw.reshape((n, 1)), grad_ell2], device)
            wp.copy(grad_ell, grad_ell2.reshape((n,)))
        if ng and (corr is not None or gl_kernel is not None):
            wp.launch(ghost_geometry, dim=ng, inputs=[nf, mother_w, grad_ell, B, int(gl_kernel is not None),
                                                      int(corr is not None)], device=device)

    def rates_of_current_state():
        if ng and not lagrangian:  # Lagrangian runs refreshed the ghosts in geometry() after the last advance
            wp.launch(ghosts, dim=ng, inputs=[nf, mother_w, kind_w, mirror_w, value_w, x, Z, h, q, w, T(g)],
                      device=device)
        if order == 2:
            wp.launch(Hq_kernel, dim=n, inputs=[h, q, Z, Hq], device=device)
            factory.launch_gather(rec_kernel, n, [ctx, x, w, ellw, no_vec, B_rec, Hq, slope2], device)
            wp.launch(_pack_slope_kernel(dtype), dim=n, inputs=[slope2, slope], device=device)
            if ng:
                wp.launch(ghost_slopes, dim=ng, inputs=[nf, mother_w, kind_w, slope], device=device)
        factory.launch_gather(kern, n, [ctx, nf, x, w, ellw, grad_ell, B, Z, h, q, slope, T(g), T(h_dry),
                                       dm, dp, dw, rho], device)

    t_stop = [t_end]

    def stage(a, b, pick_dt):
        rates_of_current_state()
        if pick_dt:
            wp.launch(partial_max, dim=nb, inputs=[rho, nf, partials], device=device)
            wp.launch(choose_dt, dim=1, inputs=[partials, nb, T(cfl), T(dt_max), T(0.0), T(t_stop[0]), clock,
                                                counter], device=device)
        wp.launch(advance, dim=nf, inputs=[clock, T(a), T(b), m0, p0, w0, x0, m, p, w, x, dm, dp, dw, h, q,
                                           int(lagrangian), T(h_dry), m, p, w, x], device=device)
        if lagrangian:
            geometry()

    def step():
        if order == 1:
            stage(0.0, 1.0, True)
        else:
            wp.launch(save_state, dim=n, inputs=[m, p, w, x, m0, p0, w0, x0], device=device)  # capturable copy
            stage(0.0, 1.0, True)
            stage(0.5, 0.5, False)
        wp.launch(health, dim=nf, inputs=[h, q, w, clock, counter, fail_step, fail_code, fail_time, fail_value],
                  device=device)

    geometry()
    fallbacks = int(flag.numpy()[:n].sum()) if corr is not None else 0
    diag = {k: [] for k in ("t", "mass", "momentum", "max_velocity", "max_surface_deviation", "dt", "min_depth")}
    H0 = setup.H0

    def record():
        hh = h.numpy()[:nf].astype(np.float64)
        qq = q.numpy()[:nf].astype(np.float64)
        ZZ = Z.numpy()[:nf].astype(np.float64)
        u = np.where(hh > h_dry, qq / np.where(hh > h_dry, hh, 1.0), 0.0)
        c = clock.numpy()
        diag["t"].append(float(c[0]))
        diag["dt"].append(float(c[2]))
        diag["mass"].append(float(np.sum(m.numpy()[:nf].astype(np.float64))))
        diag["momentum"].append(float(np.sum(p.numpy()[:nf].astype(np.float64))))
        diag["max_velocity"].append(float(np.abs(u).max()))
        diag["min_depth"].append(float(hh.min()))
        wet = hh > h_dry
        dev = float(np.abs((hh + ZZ - H0)[wet]).max()) if (H0 is not None and wet.any()) else float("nan")
        diag["max_surface_deviation"].append(dev)

    out_fields = [f.strip() for f in str(params["output_fields"]).split(",") if f.strip()]

    def fields_now():
        hh = h.numpy()[:nf].astype(np.float64)
        qq = q.numpy()[:nf].astype(np.float64)
        ZZ = Z.numpy()[:nf].astype(np.float64)
        return {"x": x.numpy()[:nf, 0].astype(np.float64), "depth": hh, "discharge": qq,
                "velocity": np.where(hh > h_dry, qq / np.where(hh > h_dry, hh, 1.0), 0.0), "surface": hh + ZZ,
                "bed": ZZ, "weight": w.numpy()[:nf].astype(np.float64), "smoothing_length": setup.ell.copy()}

    def snapshot_fields():
        return {k: v for k, v in fields_now().items() if k == "x" or not out_fields or k in out_fields}

    loop = RunLoop(case.name, "shallow_water", ops, params, npt, clock, counter, t_stop,
                   {"m": m, "p": p, "w": w, "x": x, "h": h, "q": q}, (fail_step, fail_code, fail_time, fail_value),
                   FAILURE_FIELDS, step, record, fields_now, snapshot_fields, diag,
                   dt_particle=lambda: np.argmax(rho.numpy()[:nf]),
                   after_restore=lambda t: geometry() if (lagrangian or corr is not None or gl_kernel is not None)
                   else None,
                   capture=True,
                   device=device)
    res = loop.execute(nf, t_wall0, compile_time, device)
    status = res.status
    pairs = int(grid.pair_counts(x, ellw).numpy()[:nf].astype(np.int64).sum()) if status == "ok" else -1
    res.summary = {"graph_capture": loop.capture, "dim": 1, "pairs": pairs, "form": form, "flux_function": params["flux_function"], "order": order,
                   "integrator": "euler" if order == 1 else "ssp_rk2", "lagrangian": lagrangian,
                   "pair_gradient": f"{spec.name}.flux_pair ({spec.pair_gradient})",
                   "terms": [t for t, on in (("correction matrix", corr is not None), ("grad h", gl_kernel is not None),
                                             ("MUSCL reconstruction", order == 2),
                                             ("moving particles", lagrangian)) if on],
                   "ghost_particles": ng, "correction_fallbacks": fallbacks, "cfl": cfl}
    if status == "ok":
        res.errors = case.errors(res, params)
    loop.finish(res)
    return res


@functools.cache
def _pack_Hq_kernel(dtype: str):
    T = warp_dtype(dtype)

    @wp.kernel(enable_backward=False, module="unique")
    def pack(h: wp.array(dtype=T), q: wp.array(dtype=T), Z: wp.array(dtype=T), out: wp.array2d(dtype=T)):
        i = wp.tid()
        out[i, 0] = h[i] + Z[i]
        out[i, 1] = q[i]

    return pack


@functools.cache
def _pack_slope_kernel(dtype: str):
    T, vec, _ = factory._types(dtype)

    @wp.kernel(enable_backward=False, module="unique")
    def pack(s2: wp.array2d(dtype=vec), out: wp.array(dtype=vec)):
        i = wp.tid()
        out[i] = vec(s2[i, 0][0], s2[i, 1][0], T(0.0))

    return pack


SCHEME = SchemeSpec(
    name="shallow_water",
    summary="well-balanced SPH-FV scheme for the 1-D shallow-water equations (H/X form, hydrostatic reconstruction)",
    slots={"flux": ("conservative", "antisymmetric pair gradient dW_ij of the pair fluxes (its flux_pair)"),
           "reconstruction": ("renormalised", "gradient of (H, q) for the MUSCL reconstruction (order 2)")},
    check_operators=_check_operators,
    run=run,
    params={
        "form": ("auto", "wb_x (H/X form, exact lake at rest), hydrostatic (wet/dry, emerged bumps) or auto "
                         "(hydrostatic where the initial state has dry particles or the flux is HLL)"),
        "flux_function": ("rusanov", "rusanov or hll (hll with form=hydrostatic)"),
        "order": (1, "1 (first order, forward Euler) or 2 (MUSCL + minmod, SSP-RK2)"),
        "lagrangian": (False, "particles move with the flow (weights evolve)"),
        "kernel": ("wendland_c2", "smoothing kernel"),
        "h_factor": (1.3, "smoothing length / dx"),
        "h_variation": (0.0, "relative amplitude of the per-particle variation of h"),
        "cfl": (0.0, "dt = cfl / max_i sum_j 2 w_j |dW_ij| lambda_ij (0: 0.9 at order 1, 0.45 at order 2)"),
        "dt_max": (1.0, "largest time step"),
        "dt_min": (1e-10, "a smaller time step before t_end is a failure"),
        "h_dry": (1e-6, "dry threshold: u = 0 where h <= h_dry"),
        "g": (9.81, "gravity"),
        "max_steps": (0, "stop after this many steps (0: run to t_end)"),
        "diag_every": (20, "steps between diagnostics and health checks"),
        "grad_h_operator": ("renormalised", "operator giving grad h where the flux operator needs it"),
    },
)
