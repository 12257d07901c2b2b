"""Cases of the shallow-water scheme with exact or reference solutions (docs/theory.md §4.4, g = 9.81).

lake_at_rest        Goutal bump, H = 2 (immersed) or 0.15 (emerged): max_velocity, max_surface_deviation
stoker              wet-bed dam break: h_l1, u_l1 (whole tank), *_disturbed (where the waves are), middle state
ritter              dry-bed dam break: h_l1, u_l1, *_disturbed, front_position, front_error
bump_subcritical    steady flow over the bump, q = 4.42, h_out = 2: h_l1 against Bernoulli
bump_transcritical  q = 1.53, critical at the crest, supercritical outflow: h_l1 against Bernoulli
bump_shock          q = 0.18, h_out = 0.33: h_l1, shock_position (reference 11.6656 m), shock_error,
                    discharge_l1_smooth (away from the shock); every bump case measures its steadiness (mass_rate)
"""

import numpy as np

from warp_sph.plugin import CaseSpec, InputError, Param, Validation

from .setup import ShallowWaterSetup, particle_line

G = 9.81


def goutal_bump(x):
    x = np.asarray(x, dtype=np.float64)
    return np.where((x > 8.0) & (x < 12.0), 0.2 - 0.05 * (x - 10.0) ** 2, 0.0)


def _line(p, lo, hi):
    return particle_line(lo, hi, float(p["dx"]), float(p["jitter"]), float(p["h_factor"]),
                         float(p["h_variation"]), int(p["seed"]))


def _mean_abs(err, w):
    return float(np.sum(w * np.abs(err)) / np.sum(w))


# --------------------------------------------------------------------------------------- lake at rest


def _lake_setup(p):
    x, w, ell = _line(p, 0.0, 25.0)
    Z = goutal_bump(x)
    H0 = float(p["H0"])
    h = np.maximum(H0 - Z, 0.0)
    return ShallowWaterSetup(x, w, ell, Z, h, np.zeros_like(x), (0.0, 25.0), "wall", "wall",
                             bathymetry=goutal_bump, H0=H0)


def _lake_errors(res, p):
    d = res.diagnostics
    return {"max_velocity": float(np.nanmax(d["max_velocity"])),
            "max_surface_deviation": float(np.nanmax(d["max_surface_deviation"]))}


LAKE_AT_REST = CaseSpec(
    name="lake_at_rest", scheme="shallow_water",
    validation=Validation(1e-12, "exact: a well-balanced scheme keeps the lake at rest to round-off (docs/theory.md "
                                 "§4.3)", quick=(0.2, 0.1, 0.05), full=(0.1, 0.05, 0.025), exact=True),
    units='SI',
    summary="lake at rest over the Goutal bump (H0 = 2 immersed, 0.15 emerged): exact well-balancing",
    params={"dx": (0.1, "particle spacing"), "t_end": (10.0, "end time"),
            "H0": Param(2.0, "still-water surface level (0.15 emerges the bump)", float, gt=0.0)},
    setup=_lake_setup, errors=_lake_errors, error_names=("max_velocity", "max_surface_deviation"),
    reference="docs/theory.md §4.3 theorem (lake at rest), §4.4")


# ------------------------------------------------------------------------------------------ dam breaks


def stoker_middle_state(hl: float, hr: float, g: float = G):
    """h_m solving 2(sqrt(g hl) - sqrt(g hm)) = (hm - hr) sqrt(g/2 (1/hm + 1/hr)) (bisection)."""
    f = lambda hm: 2 * (np.sqrt(g * hl) - np.sqrt(g * hm)) - (hm - hr) * np.sqrt(0.5 * g * (1 / hm + 1 / hr))  # noqa
    a, b = hr, hl
    for _ in range(64):  # the bracket shrinks 2^-64: below float64 resolution
        c = 0.5 * (a + b)
        if f(a) * f(c) <= 0:
            b = c
        else:
            a = c
    hm = 0.5 * (a + b)
    um = 2 * (np.sqrt(g * hl) - np.sqrt(g * hm))
    return hm, um, hm * um / (hm - hr)


def dam_break_exact(x, t, hl, hr, x0=0.0, g: float = G):
    """Exact depth and velocity of the dam break (Stoker for hr > 0, Ritter for hr = 0)."""
    xi = (np.asarray(x, dtype=np.float64) - x0) / t
    cl = np.sqrt(g * hl)
    h = np.full_like(xi, hl)
    u = np.zeros_like(xi)
    raref_h = (2 * cl - xi) ** 2 / (9 * g)
    raref_u = 2.0 / 3.0 * (cl + xi)
    if hr > 0:
        hm, um, S = stoker_middle_state(hl, hr, g)
        tail = um - np.sqrt(g * hm)
        r = (xi > -cl) & (xi <= tail)
        h[r], u[r] = raref_h[r], raref_u[r]
        mid = (xi > tail) & (xi <= S)
        h[mid], u[mid] = hm, um
        right = xi > S
        h[right], u[right] = hr, 0.0
    else:
        r = (xi > -cl) & (xi <= 2 * cl)
        h[r], u[r] = raref_h[r], raref_u[r]
        dry = xi > 2 * cl
        h[dry], u[dry] = 0.0, 0.0
    return h, u


def _dam_check(p, hr) -> None:
    lo, hi, x0 = float(p["lo"]), float(p["hi"]), float(p["x0"])
    if not lo < x0 < hi:
        raise InputError(f"the dam x0 = {x0:g} must lie between the walls lo = {lo:g} and hi = {hi:g}")
    if hr is not None and not hr < float(p["hl"]):
        raise InputError(f"the downstream depth hr = {hr:g} must be below the upstream depth hl = {p['hl']:g} "
                         f"(the exact solution is that of a dam breaking towards +x)")


def _dam_setup(p, hr):
    lo, hi = float(p["lo"]), float(p["hi"])
    x, w, ell = _line(p, lo, hi)
    bed = float(p["bed"])
    h = np.where(x < float(p["x0"]), float(p["hl"]), hr)
    return ShallowWaterSetup(x, w, ell, np.full_like(x, bed), h, np.zeros_like(x), (lo, hi), "wall", "wall",
                             bathymetry=lambda s: np.full_like(np.asarray(s, dtype=np.float64), bed))


def _dam_errors(res, p, hr):
    """h_l1, u_l1: weighted means of |h - h_exact|, |u - u_exact| over the whole tank, wall to wall (the still
    water included); *_disturbed: the same over the disturbed zone, the particles where the exact or the computed
    solution has left the initial state (by more than 1e-4 hl in depth or 1e-4 sqrt(g hl) in velocity); Stoker
    also the middle state (mean over the inner 60 % of the exact plateau) relative to the exact h_m, u_m; Ritter
    the wet front, where the depth falls through front_threshold (interpolated between particles), against the
    exact position of that depth, x0 + (2 sqrt(g hl) - 3 sqrt(g h_thr)) t, and u_l1_wet over the particles wet in
    both solutions (a velocity is defined where there is water)."""
    f = res.fields
    x, w, t = f["x"], f["weight"], res.time
    hl, x0, g = float(p["hl"]), float(p["x0"]), float(p["g"])
    he, ue = dam_break_exact(x, t, hl, hr, x0, g)
    out = {"h_l1": _mean_abs(f["depth"] - he, w), "u_l1": _mean_abs(f["velocity"] - ue, w)}
    h0 = np.where(x < x0, hl, hr)
    tol_h, tol_u = 1e-4 * hl, 1e-4 * np.sqrt(g * hl)
    zone = (np.abs(he - h0) > tol_h) | (np.abs(ue) > tol_u) | (np.abs(f["depth"] - h0) > tol_h) | \
        (np.abs(f["velocity"]) > tol_u)
    out["h_l1_disturbed"] = _mean_abs((f["depth"] - he)[zone], w[zone]) if zone.any() else float("nan")
    out["u_l1_disturbed"] = _mean_abs((f["velocity"] - ue)[zone], w[zone]) if zone.any() else float("nan")
    if hr > 0:
        hm, um, S = stoker_middle_state(hl, hr, g)
        tail = x0 + (um - np.sqrt(g * hm)) * t
        a, b = tail + 0.2 * (x0 + S * t - tail), tail + 0.8 * (x0 + S * t - tail)
        mid = (x >= a) & (x <= b)
        if mid.any():
            out["middle_depth"] = float(np.sum(w[mid] * f["depth"][mid]) / np.sum(w[mid]))
            out["middle_velocity"] = float(np.sum(w[mid] * f["velocity"][mid]) / np.sum(w[mid]))
        else:
            out["middle_depth"] = out["middle_velocity"] = float("nan")
        out["middle_depth_error"] = abs(out["middle_depth"] - hm) / hm
        out["middle_velocity_error"] = abs(out["middle_velocity"] - um) / um
    if hr == 0:
        thr = float(p["front_threshold"])
        order = np.argsort(x, kind="stable")
        xs, hs = x[order], f["depth"][order]
        wet = np.nonzero(hs > thr)[0]
        front = x0
        if wet.size:
            k = wet.max()
            front = float(xs[k])
            if k + 1 < len(xs) and hs[k + 1] < hs[k]:  # the crossing between the last wet particle and the next
                front = float(xs[k] + (hs[k] - thr) * (xs[k + 1] - xs[k]) / (hs[k] - hs[k + 1]))
        exact = x0 + (2 * np.sqrt(g * hl) - 3 * np.sqrt(g * thr)) * t
        out["front_position"] = front
        out["front_exact"] = exact
        out["front_error"] = abs(front - exact) / (exact - x0)
        both = (f["depth"] > thr) & (he > thr)
        out["u_l1_wet"] = _mean_abs((f["velocity"] - ue)[both], w[both]) if both.any() else float("nan")
    return out


STOKER = CaseSpec(
    name="stoker", scheme="shallow_water",
    validation=Validation(0.01, "analytic: Stoker (1957); bound 1 % of the depth (L1)",
                                quick=(0.1, 0.05, 0.025), full=(0.05, 0.025, 0.0125, 0.00625)),
    units='SI',
    summary="wet-bed dam break (Stoker), flat frictionless bed, exact solution",
    params={"dx": (0.05, "particle spacing"), "t_end": (1.5, "end time"),
            "hl": Param(1.0, "upstream depth", float, gt=0.0),
            "hr": Param(0.5, "downstream depth (> 0: a wet bed; ritter is the dry one)", float, gt=0.0),
            "x0": Param(0.0, "dam position", float), "lo": Param(-6.0, "left wall", float),
            "hi": Param(6.0, "right wall", float),
            "bed": Param(0.0, "flat bed level (> 0 exercises the X != 1 path)", float, low=0.0)},
    check=lambda p: _dam_check(p, float(p["hr"])),
    setup=lambda p: _dam_setup(p, float(p["hr"])), errors=lambda r, p: _dam_errors(r, p, float(p["hr"])),
    error_names=("h_l1", "u_l1", "h_l1_disturbed", "u_l1_disturbed", "middle_depth_error", "middle_velocity_error"),
    measure_names=("middle_depth", "middle_velocity"), primary="h_l1",
    reference="Stoker (1957); docs/theory.md §4.4 table")

RITTER = CaseSpec(
    name="ritter", scheme="shallow_water",
    validation=Validation(0.01, "analytic: Ritter (1892); bound 1 % of the depth (L1)",
                                quick=(0.1, 0.05, 0.025), full=(0.05, 0.025, 0.0125, 0.00625)),
    units='SI',
    summary="dry-bed dam break (Ritter), exact solution and front position",
    params={"dx": (0.05, "particle spacing"), "t_end": (1.0, "end time"),
            "hl": Param(1.0, "upstream depth", float, gt=0.0), "x0": Param(0.0, "dam position", float),
            "lo": Param(-6.0, "left wall", float), "hi": Param(10.0, "right wall", float),
            "bed": Param(0.0, "flat bed level", float, low=0.0),
            "front_threshold": Param(1e-3, "depth that marks the wet front", float, gt=0.0),
            "form": ("hydrostatic", "wet/dry needs the hydrostatic reconstruction")},
    check=lambda p: _dam_check(p, None),
    setup=lambda p: _dam_setup(p, 0.0), errors=lambda r, p: _dam_errors(r, p, 0.0),
    error_names=("h_l1", "u_l1", "h_l1_disturbed", "u_l1_disturbed", "u_l1_wet", "front_error"),
    measure_names=("front_position", "front_exact"), primary="h_l1",
    reference="Ritter (1892); docs/theory.md §4.4")


# ------------------------------------------------------------------------------- steady flow over bump


def _bernoulli_depth(q, E, Z, branch, g=G):
    """Depth on the sub- or supercritical branch of q^2/(2 g h^2) + h + Z = E (bisection, vectorised)."""
    hc = (q * q / g) ** (1.0 / 3.0)
    f = lambda h: q * q / (2 * g * h * h) + h + Z - E  # noqa: E731
    if branch == "sub":
        a, b = np.full_like(Z, hc), np.maximum(E - Z, hc)
    else:
        a, b = np.full_like(Z, 1e-6), np.full_like(Z, hc)
    for _ in range(64):  # the bracket shrinks 2^-64: below float64 resolution
        c = 0.5 * (a + b)
        left = f(a) * f(c) <= 0
        b = np.where(left, c, b)
        a = np.where(left, a, c)
    h = 0.5 * (a + b)
    return np.where(f(a) * f(b) <= 0, h, hc)  # no root: critical (crest)


def bump_reference(kind: str, x, g=G):
    """Bernoulli reference depth of the Goutal & Maurel bump cases; for 'shock' also (x_s, h1, h2)."""
    x = np.asarray(x, dtype=np.float64)
    Z = goutal_bump(x)
    if kind == "subcritical":
        q, hout = 4.42, 2.0
        E = q * q / (2 * g * hout**2) + hout
        return _bernoulli_depth(q, E, Z, "sub"), None
    q = 1.53 if kind == "transcritical" else 0.18
    hc = (q * q / g) ** (1.0 / 3.0)
    E1 = 1.5 * hc + 0.2
    h = np.where(x <= 10.0, _bernoulli_depth(q, E1, Z, "sub"), _bernoulli_depth(q, E1, Z, "super"))
    if kind == "transcritical":
        return h, None
    hout = 0.33
    E2 = q * q / (2 * g * hout**2) + hout
    # the jump: same momentum function q^2/h + g h^2/2 on both branches; a coarse scan, then a fine one around
    # the best coarse point (resolution 15 / 1500 / 500 = 2e-5 m)
    M = lambda hh: q * q / hh + 0.5 * g * hh * hh  # noqa: E731
    hc_tol = hc * (1 + 1e-6)

    def best(xs_grid):
        Zs = goutal_bump(xs_grid)
        h1 = _bernoulli_depth(q, E1, Zs, "super")
        h2 = _bernoulli_depth(q, E2, Zs, "sub")
        valid = (h2 > hc_tol) & (h1 < hc / (1 + 1e-6))  # both branches exist (away from the critical crest)
        k = int(np.argmin(np.where(valid, np.abs(M(h1) - M(h2)), np.inf)))
        return k, xs_grid, h1, h2

    k, grid, _, _ = best(np.linspace(10.0, 25.0, 1501))
    k, grid, h1, h2 = best(np.linspace(grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)], 1001))
    xs = float(grid[k])
    h = np.where(x <= xs, h, _bernoulli_depth(q, E2, Z, "sub"))
    return h, (xs, float(h1[k]), float(h2[k]))


BUMPS = {"subcritical": (4.42, "outflow", 2.0, 2.0), "transcritical": (1.53, "outflow", 0.66, 0.66),
         "shock": (0.18, "outflow", 0.33, 0.33)}


def _bump_setup(p, kind):
    q_in, right, hout, H_init = BUMPS[kind]
    x, w, ell = _line(p, 0.0, 25.0)
    Z = goutal_bump(x)
    h = np.maximum(H_init - Z, 0.0)
    return ShallowWaterSetup(x, w, ell, Z, h, np.zeros_like(x), (0.0, 25.0), "inflow", right, left_value=q_in,
                             right_value=hout, bathymetry=goutal_bump)


def _bump_errors(res, p, kind):
    f = res.fields
    ref, shock = bump_reference(kind, f["x"], float(p["g"]))
    out = {"h_l1": _mean_abs(f["depth"] - ref, f["weight"])}
    q_in = BUMPS[kind][0]
    out["discharge_l1"] = _mean_abs(f["discharge"] - q_in, f["weight"]) / q_in
    # steadiness: the mass rate over the last tenth of the run, relative to the inflow discharge
    d = res.diagnostics
    t, M = np.asarray(d["t"], dtype=np.float64), np.asarray(d["mass"], dtype=np.float64)
    k = int(np.searchsorted(t, 0.9 * t[-1])) if len(t) > 1 else 0
    out["mass_rate"] = float(abs(M[-1] - M[k]) / (t[-1] - t[k]) / q_in) if len(t) > 1 and t[-1] > t[k] \
        else float("nan")
    if shock is not None:
        xs, h1, h2 = shock
        x, h = f["x"], f["depth"]
        mid = 0.5 * (h1 + h2)
        sel = np.nonzero((x > 10.0) & (h > mid))[0]
        pos = float(x[sel[0]]) if sel.size else float("nan")
        if sel.size and sel[0] > 0:  # linear interpolation of the crossing
            a, b = sel[0] - 1, sel[0]
            pos = float(x[a] + (mid - h[a]) * (x[b] - x[a]) / (h[b] - h[a]))
        out["shock_position"] = pos
        out["shock_reference"] = xs
        out["shock_error"] = abs(pos - xs)
        away = np.abs(x - xs) > 0.25 + 5 * float(p["dx"])  # the discharge away from the (smeared) shock
        out["discharge_l1_smooth"] = _mean_abs(f["discharge"][away] - q_in, f["weight"][away]) / q_in
    return out


def _bump_case(kind, t_end, summary):
    names = ("h_l1", "discharge_l1") + (("shock_error", "discharge_l1_smooth") if kind == "shock" else ())
    measures = ("mass_rate",) + (("shock_position", "shock_reference") if kind == "shock" else ())
    return CaseSpec(
        name=f"bump_{kind}", scheme="shallow_water", summary=summary,
    units='SI',
        params={"dx": (0.1, "particle spacing"), "t_end": (t_end, "end time (steady state)")},
        setup=lambda p: _bump_setup(p, kind), errors=lambda r, p: _bump_errors(r, p, kind), error_names=names,
        measure_names=measures,
        reference="Goutal & Maurel (1997); SWASHES (Delestre et al. 2013); docs/theory.md §4.4",
        validation=Validation(BUMP_TOLERANCE[kind], "analytic: the steady state (Goutal & Maurel 1997; SWASHES, "
                              f"Delestre et al. 2013); bound {100 * BUMP_TOLERANCE[kind]:g} % of the depth (L1)",
                              quick=(0.4, 0.2, 0.1), full=(0.1, 0.05, 0.025)))


#: the validation matrix's bound on the bump cases' depth error: the smooth flows 0.5 %; the transcritical one 5 %
#: (its critical point at the crest is where a consistent reconstruction loses an order) and the shock 2 %
BUMP_TOLERANCE = {"subcritical": 0.005, "transcritical": 0.05, "shock": 0.02}


CASES = [
    LAKE_AT_REST, STOKER, RITTER,
    # end times: steady to a mass rate below 1e-6 of the inflow discharge at dx = 0.1 (measure mass_rate)
    _bump_case("subcritical", 300.0, "steady subcritical flow over the Goutal bump (q = 4.42, h_out = 2)"),
    _bump_case("transcritical", 150.0, "transcritical flow without shock (q = 1.53), critical at the crest"),
    _bump_case("shock", 400.0, "transcritical flow with a shock (q = 0.18, h_out = 0.33), x_s = 11.6656 m"),
]
