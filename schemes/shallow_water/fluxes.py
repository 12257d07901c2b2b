# NOTE: no `from __future__ import annotations` here: Warp must evaluate kernel annotations.
"""Pair fluxes of the shallow-water scheme (docs/theory.md §4.2-4.3), as swappable ``wp.func``s.

Numerical fluxes (``FLUX_FUNCTIONS``): the normal flux G(U_L, U_R; n) of U = (h, q), F = (q, q u + g h^2 / 2)
along n = +-1 — Rusanov (local Lax-Friedrichs) or HLL. Forms (``FORMS``): how a pair's mass and momentum fluxes
are assembled from the reconstructed interface states —

* ``wb_x``: H = h + Z, X = h / H, diffusion on H, pressure g/2 X_ij (H_ij^2 - H_i^2) written pairwise so that it
  cancels the source g/2 H_i^2 sum_j w_j 2 X_ij dW_ij term by term (exact lake at rest on any particles);
* ``hydrostatic``: the pairwise hydrostatic reconstruction Z* = max(Z_i, Z_j), h*_i = max(0, H_i - Z*), momentum
  in difference form (exact at rest over emerged bumps, positive depths).

A form returns (G_h, G_q, lambda): the pass adds -2 w_j |dW_ij| G to the mass and momentum rates of particle i
and 2 w_j |dW_ij| lambda to its spectral radius.
"""

import functools

import warp as wp

from warp_sph.plugin import warp_types


@functools.cache
def state_funcs(dtype: str, lagrangian: bool):
    """(minmod, velocity, particle_state)."""
    T = warp_types(dtype)[0]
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

    return minmod, velocity, particle_state


@functools.cache
def _limiters(dtype: str):
    """name -> wp.func (c, D) -> the limited increment from particle i to j. c = s_i . (x_j - x_i) is the
    increment the reconstruction gradient predicts over the pair, D = U_j - U_i the pair difference; the
    interface state is U_i + delta / 2. D_up = 2 c - D is the upwind difference (on a lattice with a central
    gradient, U_i - U_{i-1}: the MUSCL of vertex-centred finite volumes)."""
    T = warp_types(dtype)[0]
    zero = T(0.0)
    two = T(2.0)
    minmod = state_funcs(dtype, False)[0]

    @wp.func
    def limit_minmod(c: T, D: T):
        # minmod of the predicted increment and the pair difference: the interface stays between U_i and the
        # pair midpoint value
        return minmod(c, D)

    @wp.func
    def limit_mc(c: T, D: T):
        # monotonised central (van Leer 1977): minmod(c, 2 D, 2 D_up)
        return minmod(c, minmod(two * D, two * (two * c - D)))

    @wp.func
    def limit_van_leer(c: T, D: T):
        # van Leer's harmonic limiter 2 D_up D / (D_up + D) where D_up and D agree in sign
        Du = two * c - D
        r = zero
        if Du * D > zero:
            r = two * Du * D / (Du + D)
        return r

    @wp.func
    def limit_van_albada(c: T, D: T):
        # van Albada: D_up D (D_up + D) / (D_up^2 + D^2) where D_up and D agree in sign
        Du = two * c - D
        r = zero
        if Du * D > zero:
            r = Du * D * (Du + D) / (Du * Du + D * D)
        return r

    @wp.func
    def limit_superbee(c: T, D: T):
        # Roe's superbee: the larger of minmod(2 D_up, D) and minmod(D_up, 2 D), the most compressive TVD limiter
        Du = two * c - D
        a = minmod(two * Du, D)
        b = minmod(Du, two * D)
        r = a
        if wp.abs(b) > wp.abs(a):
            r = b
        return r

    return {"minmod": limit_minmod, "mc": limit_mc, "van_leer": limit_van_leer, "van_albada": limit_van_albada,
            "superbee": limit_superbee}


#: MUSCL limiter name -> what it is (order 2; the pair form of each: see _limiters)
LIMITERS = {"minmod": "minmod(c, D) of the predicted increment c = s_i . x_ji and the pair difference D: the most "
                      "diffusive (the interface stays on the near half of the pair)",
            "mc": "monotonised central, minmod(c, 2 D, 2 D_up) with the upwind difference D_up = 2 c - D",
            "van_leer": "van Leer's harmonic limiter 2 D_up D / (D_up + D)",
            "van_albada": "van Albada's D_up D (D_up + D) / (D_up^2 + D^2)",
            "superbee": "Roe's superbee, the larger in magnitude of minmod(2 D_up, D) and minmod(D_up, 2 D): the most "
                        "compressive TVD limiter"}


@functools.cache
def interface_func(dtype: str, limiter: str):
    """wp.func (hi, Hi, qi, sHi, sqi, hj, Hj, qj, sHj, sqj, d, h_dry) -> (HL, HR, qL, qR): the MUSCL states of
    (H, q) at the pair midpoint between two wet particles (order 2), s the particles' slopes, d = x_j - x_i; a pair
    with a dry side stays first order (at rest H is not constant across a wet/dry front, and a reconstructed H
    there would break the hydrostatic balance of the emerged bed)."""
    T = warp_types(dtype)[0]
    half = T(0.5)
    two = T(2.0)
    limit = _limiters(dtype)[limiter]

    @wp.func
    def interface(hi: T, Hi: T, qi: T, sHi: T, sqi: T, hj: T, Hj: T, qj: T, sHj: T, sqj: T, d: T, h_dry: T):
        HL = Hi
        HR = Hj
        qL = qi
        qR = qj
        if hi > h_dry and hj > h_dry:
            # positivity: the surface increment to the interface is at most the particle's depth, so that the
            # interface depth lies in [0, 2 h] (as in finite-volume MUSCL, where the two faces average to h): the
            # mass a particle sends out then stays below 2 h dt sum_j 2 w_j |A_ij| lambda_ij, and the depth stays
            # non-negative for cfl <= 1/2
            HL = Hi + half * wp.clamp(limit(sHi * d, Hj - Hi), -two * hi, two * hi)
            HR = Hj - half * wp.clamp(limit(sHj * d, Hj - Hi), -two * hj, two * hj)
            qL = qi + half * limit(sqi * d, qj - qi)
            qR = qj - half * limit(sqj * d, qj - qi)
        return HL, HR, qL, qR

    return interface


@functools.cache
def pair_states_func(dtype: str, order: int, limiter: str, variable: str):
    """wp.func (hi, Hi, qi, ui, sHi, sbi, hj, Hj, qj, uj, sHj, sbj, d, h_dry) -> (HL, HR, bL, bR): the states of a
    pair at its interface, shared by the forward pass and its backward-enabled twin. b is the second variable, q
    or u (`variable` "velocity", order 2 only); order 1 takes the particles' own (H, b), order 2 the MUSCL states
    of interface_func with the slopes s (read only at order 2)."""
    T = warp_types(dtype)[0]
    muscl = order == 2
    by_velocity = muscl and variable == "velocity"
    interface = interface_func(dtype, limiter)

    @wp.func
    def pair_states(hi: T, Hi: T, qi: T, ui: T, sHi: T, sbi: T, hj: T, Hj: T, qj: T, uj: T, sHj: T, sbj: T, d: T,
                    h_dry: T):
        HL = Hi
        HR = Hj
        bi = qi
        bj = qj
        if wp.static(by_velocity):
            bi = ui
            bj = uj
        bL = bi
        bR = bj
        if wp.static(muscl):
            HL, HR, bL, bR = interface(hi, Hi, bi, sHi, sbi, hj, Hj, bj, sHj, sbj, d, h_dry)
        return HL, HR, bL, bR

    return pair_states


@functools.cache
def _physical_fluxes(dtype: str):
    T = warp_types(dtype)[0]
    half = T(0.5)

    @wp.func
    def physical_fluxes(hL: T, qL: T, uL: T, hR: T, qR: T, uR: T, n: T, g: T):
        # wave speeds sqrt(g h) and the normal fluxes F(U).n = (q n, (q u + g h^2 / 2) n) of both states
        cL = wp.sqrt(g * hL)
        cR = wp.sqrt(g * hR)
        FhL = qL * n
        FhR = qR * n
        FqL = (qL * uL + half * g * hL * hL) * n
        FqR = (qR * uR + half * g * hR * hR) * n
        return cL, cR, FhL, FhR, FqL, FqR

    return physical_fluxes


@functools.cache
def _rusanov(dtype: str):
    T = warp_types(dtype)[0]
    half = T(0.5)
    physical_fluxes = _physical_fluxes(dtype)

    @wp.func
    def rusanov(hL: T, qL: T, uL: T, hR: T, qR: T, uR: T, n: T, g: T, h_dry: T):
        cL, cR, FhL, FhR, FqL, FqR = physical_fluxes(hL, qL, uL, hR, qR, uR, n, g)
        lam = wp.max(wp.abs(uL) + cL, wp.abs(uR) + cR)
        Gh = half * (FhL + FhR) - half * lam * (hR - hL)
        Gq = half * (FqL + FqR) - half * lam * (qR - qL)
        return Gh, Gq, lam

    return rusanov


@functools.cache
def _hll(dtype: str):
    T = warp_types(dtype)[0]
    zero = T(0.0)
    two = T(2.0)
    physical_fluxes = _physical_fluxes(dtype)
    rusanov = _rusanov(dtype)

    @wp.func
    def hll(hL: T, qL: T, uL: T, hR: T, qR: T, uR: T, n: T, g: T, h_dry: T):
        # HLL with the Davis wave-speed estimates, falling back to Rusanov where both speeds vanish; against a dry
        # side the speeds of the rarefaction into a dry bed (Toro 2001): the front moves at u + 2 c, not u + c
        Gh, Gq, lam = rusanov(hL, qL, uL, hR, qR, uR, n, g, h_dry)
        cL, cR, FhL, FhR, FqL, FqR = physical_fluxes(hL, qL, uL, hR, qR, uR, n, g)
        sL = wp.min(uL * n - cL, uR * n - cR)
        sR = wp.max(uL * n + cL, uR * n + cR)
        # (only where exactly one side is dry, so that the flux stays antisymmetric: G(U_i, U_j, n) = -G(U_j, U_i, -n))
        if hR <= h_dry and hL > h_dry:
            sL = uL * n - cL
            sR = uL * n + two * cL
        elif hL <= h_dry and hR > h_dry:
            sL = uR * n - two * cR
            sR = uR * n + cR
        sL = wp.min(sL, zero)
        sR = wp.max(sR, zero)
        if sR - sL > zero:
            Gh = (sR * FhL - sL * FhR + sL * sR * (hR - hL)) / (sR - sL)
            Gq = (sR * FqL - sL * FqR + sL * sR * (qR - qL)) / (sR - sL)
        lam = wp.max(sR, -sL)
        return Gh, Gq, lam

    return hll


#: flux function name -> factory (dtype) -> wp.func (hL, qL, uL, hR, qR, uR, n, g, h_dry) -> (G_h, G_q, lambda)
FLUX_FUNCTIONS = {"rusanov": _rusanov, "hll": _hll}


#: the second variable MUSCL reconstructs beside the surface H (order 2) -> what it is
RECONSTRUCTED = {"discharge": "(H, q): q reconstructed, u = q / h at the interface (unbounded where h is small)",
                 "velocity": "(H, u): u reconstructed and q = h u at the interface, u bounded by the neighbours' "
                             "velocities (Audusse et al. 2004; the wet/dry front's thin film cannot run ahead)"}


@functools.cache
def form_func(form: str, flux: str, dtype: str, lagrangian: bool, variable: str = "discharge"):
    """wp.func (HL, HR, bL, bR, Hi, Xi, ui, v0i, hi, qi, Zi, Hj, Xj, v0j, Zj, n, g, h_dry) -> (G_h, G_q, lambda),
    with (bL, bR) the interface discharges (variable "discharge") or velocities ("velocity")."""
    T = warp_types(dtype)[0]
    half = T(0.5)
    zero = T(0.0)
    minmod, velocity, particle_state = state_funcs(dtype, lagrangian)
    normal_flux = FLUX_FUNCTIONS[flux](dtype)
    by_velocity = variable == "velocity"

    @wp.func
    def interface_uq(hL: T, bL: T, h_dry: T):
        # (u, q) at an interface of depth hL from the reconstructed discharge or velocity bL
        u = zero
        q = zero
        if wp.static(by_velocity):
            u = bL
            q = hL * bL
        else:
            u = velocity(hL, bL, h_dry)
            q = bL
        return u, q

    if form == "wb_x":

        @wp.func
        def wb_x(HL: T, HR: T, bL: T, bR: T, Hi: T, Xi: T, ui: T, v0i: T, hi: T, qi: T, Zi: T, Hj: T, Xj: T, v0j: T,
                 Zj: T, n: T, g: T, h_dry: T):
            hL = Xi * HL
            hR = Xj * HR
            uL, qL = interface_uq(hL, bL, h_dry)
            uR, qR = interface_uq(hR, bR, h_dry)
            qhL = qL - v0i * hL
            qhR = qR - v0j * hR
            lam = wp.max(wp.abs(uL - v0i) + wp.sqrt(g * wp.max(hL, zero)),
                         wp.abs(uR - v0j) + wp.sqrt(g * wp.max(hR, zero)))
            Gh = half * (qhL + qhR) * n - half * lam * (HR - HL)
            Gq = half * (qhL * uL + qhR * uR) * n - half * lam * (qR - qL)
            # g h dH integrated from particle i to the pair midpoint along the straight path of (H, Z): exact for
            # a linear h, zero at rest (H_ij = H_i), and on a flat stretch the conservative g/2 (h_ij^2 - h_i^2)
            Hij = half * (Hi + Hj)
            hij = half * (hi + Xj * Hj)
            press = half * g * (Hij - Hi) * (hi + hij) * n
            return Gh, Gq + press, lam

        return wb_x

    @wp.func
    def hydrostatic(HL: T, HR: T, bL: T, bR: T, Hi: T, Xi: T, ui: T, v0i: T, hi: T, qi: T, Zi: T, Hj: T, Xj: T,
                    v0j: T, Zj: T, n: T, g: T, h_dry: T):
        hLc = wp.max(HL - Zi, zero)
        Zs = wp.max(Zi, Zj)
        hsL = wp.max(HL - Zs, zero)
        hsR = wp.max(HR - Zs, zero)
        uL, qL = interface_uq(hLc, bL, h_dry)
        uR, qR = interface_uq(wp.max(HR - Zj, zero), bR, h_dry)
        Gh, Gq, lam = normal_flux(hsL, hsL * uL, uL, hsR, hsR * uR, uR, n, g, h_dry)
        Fqi = (qi * ui + half * g * hi * hi) * n
        return Gh, Gq + half * g * (hLc * hLc - hsL * hsL) * n - Fqi, lam

    return hydrostatic


#: form name -> what it is
FORMS = {"wb_x": "H/X form: exact lake at rest on any particles (Rusanov on H)",
         "hydrostatic": "pairwise hydrostatic reconstruction: wet/dry, emerged bumps (Rusanov or HLL)"}
