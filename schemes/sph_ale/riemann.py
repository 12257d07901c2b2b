# NOTE: no `from __future__ import annotations` here: Warp must evaluate kernel annotations.
"""One-dimensional Riemann problems of the barotropic (Tait) fluid, the states of SPH-ALE's pair fluxes
(docs/theory.md §3.5).

Along the pair direction n (from particle i to j) the left state (rho_L, u_L = u_i.n, p_L) and the right state
(rho_R, u_R = u_j.n, p_R) meet; the solution at the interface is the star state (u*, p*, rho*). For a barotropic
EOS p = p(rho) the star region has one density (no contact discontinuity in rho): rho* = rho(p*).

* ``acoustic`` (linearised; Zhang, Hu & Adams 2017), with the mean impedance Z = (rho_L c_L + rho_R c_R)/2:
      u* = (u_L + u_R)/2 + (p_L - p_R)/(2 Z),        p* = (p_L + p_R)/2 + Z (u_L - u_R)/2;
* ``exact`` for the Tait EOS p = B((rho/rho0)^gamma - 1) + p_bg, c = c0 (rho/rho0)^((gamma-1)/2): the star density
  solves f_L(rho*) + f_R(rho*) + u_R - u_L = 0 with, per side K,
      rarefaction (rho* <= rho_K): f_K = 2/(gamma-1) (c(rho*) - c_K)   (= c_K ln(rho*/rho_K) at gamma = 1),
      shock       (rho* >  rho_K): f_K = sqrt((p* - p_K)(rho* - rho_K) / (rho* rho_K))  (Rankine-Hugoniot of mass
                                   and momentum; the barotropic fluid has no energy equation),
  then u* = (u_L + u_R)/2 + (f_R - f_L)/2, p* = p(rho*). Newton from the acoustic guess, NEWTON_ITERATIONS fixed
  steps (quadratic convergence: from the acoustic guess, whose relative error is O(Ma^2), three steps reach
  round-off at WCSPH Mach numbers; the fixed count keeps the pair term a pure function of its two states, which
  conservation to round-off needs).

Both solvers are written so that swapping the states and reversing n gives -u* and the same p*, rho* bit for bit
(every sum is of two commuting terms, every difference an exact negation): the pair fluxes are then exactly
antisymmetric. States are carried as density deviations rho - rho0 (the wcsph convention: float32 keeps them).

:func:`star_state` is the numpy edge (tests, plots): arrays of left and right states in, (u*, p*, rho*) out.
"""

import functools

import numpy as np
import warp as wp

from warp_sph.plugin import InputError, check_choice, init, numpy_dtype, resolve_device, resolve_dtype, warp_types

from ..tank.physics import density_funcs, log1p_func, physics_struct

#: fixed Newton steps of the exact solver (from the acoustic guess)
NEWTON_ITERATIONS = 5
#: the solvers a run may choose (parameter ``riemann``)
SOLVERS = ("acoustic", "exact")


@functools.cache
def tait_funcs(dtype: str):
    """(sound_speed, sound_speed_p, log1p, expm1_x): c(rho') = c0 (1 + rho'/rho0)^((gamma-1)/2); the same from a
    state's pressure and density, c = sqrt(gamma (p - p_bg + B) / rho) (equal on the EOS, without its log and exp:
    for states whose density came from their pressure, such as reconstructed ones); log1p and expm1(y)/y accurate
    for small arguments (Goldberg's and Kahan's forms)."""
    T = warp_types(dtype)[0]
    P = physics_struct(dtype)
    log1p = log1p_func(dtype)

    @wp.func
    def expm1_x(y: T):
        # expm1(y) / y, 1 at y = 0
        u = wp.exp(y)
        if u == T(1.0):
            return T(1.0)
        lu = wp.log(u)
        if lu == T(0.0):
            return T(1.0)
        return (u - T(1.0)) / lu

    @wp.func
    def sound_speed(phys: P, d: T):
        return phys.c0 * wp.exp(T(0.5) * (phys.gamma - T(1.0)) * log1p(d / phys.rho0))

    @wp.func
    def sound_speed_p(phys: P, d: T, p: T):
        return wp.sqrt(wp.max(phys.gamma * (p - phys.p_bg + phys.tait_B), T(0.0)) / (phys.rho0 + d))

    return sound_speed, sound_speed_p, log1p, expm1_x


@functools.cache
def solver_func(name: str, dtype: str):
    """wp.func (phys, dL, uL, pL, cL, dR, uR, pR, cR) -> (u*, p*, d*) of one solver (d: density deviations, c: the
    states' sound speeds, computed once by the caller)."""
    check_choice("riemann", name, SOLVERS)
    T = warp_types(dtype)[0]
    P = physics_struct(dtype)
    pressure, density_deviation = density_funcs(dtype)
    sound_speed, _, log1p, expm1_x = tait_funcs(dtype)
    half = T(0.5)

    @wp.func
    def acoustic(phys: P, dL: T, uL: T, pL: T, cL: T, dR: T, uR: T, pR: T, cR: T):
        Z = half * ((phys.rho0 + dL) * cL + (phys.rho0 + dR) * cR)
        us = half * (uL + uR) + (pL - pR) / (T(2.0) * Z)
        ps = half * (pL + pR) + half * Z * (uL - uR)
        return us, ps, density_deviation(phys, ps)

    if name == "acoustic":
        return acoustic

    @wp.func
    def branch(phys: P, d: T, dK: T, pK: T, cK: T):
        # f_K(rho*) and its derivative, rho* = rho0 + d
        rho = phys.rho0 + d
        rK = phys.rho0 + dK
        f = T(0.0)
        df = T(0.0)
        if d > dK:  # shock
            p = pressure(phys, d)
            g = (p - pK) * (d - dK) / (rho * rK)
            f = wp.sqrt(wp.max(g, T(0.0)))
            c = sound_speed(phys, d)
            dg = (c * c * (d - dK) + (p - pK)) / (rho * rK) - g / rho
            df = cK / rK
            if f > T(0.0):
                df = dg / (T(2.0) * f)
        else:  # rarefaction: c_K (exp(a L) - 1)/a with a = (gamma - 1)/2, L = ln(rho*/rho_K)
            L = log1p((d - dK) / rK)
            a = half * (phys.gamma - T(1.0))
            f = cK * L * expm1_x(a * L)
            df = sound_speed(phys, d) / rho
        return f, df

    @wp.func
    def exact(phys: P, dL: T, uL: T, pL: T, cL: T, dR: T, uR: T, pR: T, cR: T):
        us0, ps0, d = acoustic(phys, dL, uL, pL, cL, dR, uR, pR, cR)
        du = uR - uL
        floor = T(-0.9) * phys.rho0
        for _k in range(NEWTON_ITERATIONS):
            fL, dfL = branch(phys, d, dL, pL, cL)
            fR, dfR = branch(phys, d, dR, pR, cR)
            d = wp.max(d - ((fL + fR) + du) / (dfL + dfR), floor)
        fL, dfL = branch(phys, d, dL, pL, cL)
        fR, dfR = branch(phys, d, dR, pR, cR)
        us = half * (uL + uR) + half * (fR - fL)
        return us, pressure(phys, d), d

    return exact


@functools.cache
def star_kernel(name: str, dtype: str):
    T = warp_types(dtype)[0]
    P = physics_struct(dtype)
    pressure = density_funcs(dtype)[0]
    sound_speed = tait_funcs(dtype)[0]
    solve = solver_func(name, dtype)

    @wp.kernel(enable_backward=False, module="unique")
    def star(phys: P, dL: wp.array(dtype=T), uL: wp.array(dtype=T), dR: wp.array(dtype=T), uR: wp.array(dtype=T),
             us: wp.array(dtype=T), ps: wp.array(dtype=T), ds: wp.array(dtype=T)):
        i = wp.tid()
        a, b, c = solve(phys, dL[i], uL[i], pressure(phys, dL[i]), sound_speed(phys, dL[i]), dR[i], uR[i],
                        pressure(phys, dR[i]), sound_speed(phys, dR[i]))
        us[i] = a
        ps[i] = b
        ds[i] = c

    return star


def star_state(solver: str, rho_L, u_L, rho_R, u_R, c0: float, rho0: float = 1.0, gamma: float = 7.0,
               p_bg: float = 0.0, dtype: str = "float64", device: str | None = None):
    """(u*, p*, rho*) of the 1-D Riemann problems between left states (rho_L, u_L) and right states (rho_R, u_R)
    of the Tait fluid (pressures from the EOS), numpy arrays in and out."""
    init()
    check_choice("riemann", solver, SOLVERS)
    dtype, device = resolve_dtype(dtype), resolve_device(device)
    arrs = [np.atleast_1d(np.asarray(a, dtype=np.float64)) for a in (rho_L, u_L, rho_R, u_R)]
    n = max(a.size for a in arrs)
    try:
        arrs = [np.broadcast_to(a, (n,)) for a in arrs]
    except ValueError:
        raise InputError("star_state: rho_L, u_L, rho_R and u_R must have one length (or be scalars)") from None
    if not (np.all(arrs[0] > 0) and np.all(arrs[2] > 0)):
        raise InputError("star_state: densities must be positive")
    T = warp_types(dtype)[0]
    phys = physics_struct(dtype)()
    phys.c0, phys.rho0, phys.gamma, phys.p_bg = T(c0), T(rho0), T(gamma), T(p_bg)
    phys.tait_B = T(rho0 * c0**2 / gamma)
    npt = numpy_dtype(dtype)
    dev = lambda a: wp.array((a - rho0).astype(npt), dtype=T, device=device)  # noqa: E731
    vel = lambda a: wp.array(np.ascontiguousarray(a).astype(npt), dtype=T, device=device)  # noqa: E731
    out = [wp.zeros(n, dtype=T, device=device) for _ in range(3)]
    wp.launch(star_kernel(solver, dtype), dim=n, inputs=[phys, dev(arrs[0]), vel(arrs[1]), dev(arrs[2]),
                                                         vel(arrs[3]), *out], device=device)
    us, ps, ds = (o.numpy().astype(np.float64) for o in out)
    return us, ps, rho0 + ds
