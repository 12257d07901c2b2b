"""Verification cases of the weakly-compressible scheme without a free surface (docs/theory.md §5); the tank
cases (hydrostatic, dam breaks) are in :mod:`.cases_tank`.

taylor_green   2-D periodic vortex, Re = 100: velocity_l1 (PySPH's definition), decay_rate, decay_rate_error
poiseuille     periodic channel between no-slip plates with a body force: velocity_l2 against the start-up series
couette        periodic channel, upper plate sliding: velocity_l2 against the start-up series"""

import math

import numpy as np

from warp_sph.plugin import CaseSpec, InputError, Param, Validation, graded_lattice

from ..tank.setup import WCSPHSetup, block

DIFFUSION = ("none", "molteni", "antuono")


def check_fits(name: str, dx: float, length: float, what: str, across: int = 4) -> None:
    """Refuse a dx that leaves fewer than `across` particles over a length of the domain."""
    if dx * across > length * (1 + 1e-12):
        raise InputError(f"dx = {dx:g} is too large for case {name!r}: {what} is {length:g}, which holds fewer "
                         f"than {across} particles; use dx <= {length / across:g}")


def check_divides(name: str, dx: float, length: float, what: str) -> None:
    """Refuse a dx that does not divide a length the fluid fills from wall to wall: the lattice would end off the
    far wall (at dx = 0.035 in a gap of 1, a row 0.57 dx from the moving plate: Couette's error rose 6x)."""
    n = length / dx
    if abs(n - round(n)) > 1e-6 * max(n, 1.0):
        lo, hi = math.floor(n), math.ceil(n)
        raise InputError(f"dx = {dx:g} does not divide {what} = {length:g} ({n:.4g} spacings) in case {name!r}: the "
                         f"particles would not fill it from wall to wall; use dx = {length:g} / n, e.g. "
                         f"{length / hi:.6g} ({hi}) or {length / max(lo, 1):.6g} ({max(lo, 1)})")


def jitter_positions(x, p, box=None, periodic=False):
    """The fluid positions moved by uniform noise of p["jitter"] dx per axis (seeded by p["seed"]; the walls stay
    regular), wrapped into the box along the periodic axes (periodic: True for every axis, or one flag per axis).
    A fluid particle half a spacing from a wall stays inside it (jitter < 0.5)."""
    j = float(p["jitter"])
    if j:
        rng = np.random.default_rng(int(p["seed"]))
        x = x + rng.uniform(-j, j, x.shape) * float(p["dx"])
        axes = [a for a in range(x.shape[1]) if (periodic if isinstance(periodic, bool) else periodic[a])]
        for a in axes:
            x[:, a] = box[a, 0] + np.mod(x[:, a] - box[a, 0], box[a, 1] - box[a, 0])
    return x


def _tg_exact(x, t, Re, U=1.0):
    b = -8 * np.pi**2 / Re
    u = -U * np.exp(b * t) * np.cos(2 * np.pi * x[:, 0]) * np.sin(2 * np.pi * x[:, 1])
    v = U * np.exp(b * t) * np.sin(2 * np.pi * x[:, 0]) * np.cos(2 * np.pi * x[:, 1])
    return np.stack([u, v], axis=1), b


def _tg_setup(p):
    dx = float(p["dx"])
    box = np.array([[0.0, 1.0], [0.0, 1.0]])
    ratio = float(p["graded"])
    masses = None
    if ratio > 1.0:  # variable resolution: a periodic graded lattice, h_i from the particle volume
        g = graded_lattice(int(round(1.0 / dx)), 2, ratio=ratio, periodic=True)
        x, vols = g.positions, g.volumes
    else:
        x = jitter_positions(block([0, 0], [1, 1], dx, 2), p, box, True)
        vols = np.full(len(x), dx * dx)
    vel, _ = _tg_exact(x, 0.0, float(p["Re"]))
    c0 = float(p["c0"])
    rho0 = 1.0
    pres = -0.25 * rho0 * (np.cos(4 * np.pi * x[:, 0]) + np.cos(4 * np.pi * x[:, 1]))
    gamma = float(p["gamma"])
    Bc = rho0 * c0**2 / gamma
    pbg = float(p["p_bg"])
    rho = rho0 * (pres / Bc + 1.0) ** (1.0 / gamma)
    masses = rho * vols
    return WCSPHSetup(2, x, vel, rho0, dx, box=box, periodic=(True, True), nu=1.0 / float(p["Re"]),
                      alpha=float(p["alpha"]), c0=c0, gamma=gamma, diffusion=p["diffusion"], fluid_rho=rho, p_bg=pbg,
                      shifting=bool(p["shifting"]), U_ref=1.0, density=p["density"], fluid_m=masses,
                      variable_h=ratio > 1.0)


def _tg_errors(res, p):
    """velocity_l1_vector = sum |u - u_exact| / sum |u_exact| (vector norm, particle mean), velocity_linf =
    max |u - u_exact| / max |u_exact|; velocity_l1 is PySPH's (speed magnitudes only, blind to a rotated or
    misplaced vortex); kinetic_energy_error = |E(t)/E_exact(t) - 1| at the end (E = sum m |u|^2 / 2, E_exact its
    t = 0 value times exp(2 b t)); ke_decay_rate_error: the rate of a least-squares fit of log E(t) over the last
    90 % of the run against 2 b; decay_rate(_error): PySPH's fit of log max|u| (one particle: noisy)."""
    Re = float(p["Re"])
    ue, b = _tg_exact(res.fields["x"], res.time, Re)
    u = res.fields["velocity"]
    sp = np.linalg.norm(u, axis=1)
    se = np.linalg.norm(ue, axis=1)
    d = res.diagnostics
    t, vmax, ke = d["t"], d["max_velocity"], d["kinetic_energy"]
    sel = t > 0.1 * t[-1]
    fit = float(np.polyfit(t[sel], np.log(vmax[sel]), 1)[0]) if sel.sum() >= 2 else float("nan")
    kfit = float(np.polyfit(t[sel], np.log(ke[sel]), 1)[0]) if sel.sum() >= 2 else float("nan")
    ke_exact = ke[0] * np.exp(2 * b * res.time)
    return {"velocity_l1": float(np.mean(np.abs(sp - se)) / np.mean(se)),
            "velocity_l1_vector": float(np.mean(np.linalg.norm(u - ue, axis=1)) / np.mean(se)),
            "velocity_linf": float(np.max(np.linalg.norm(u - ue, axis=1)) / np.max(se)),
            "kinetic_energy_error": float(abs(ke[-1] / ke_exact - 1.0)),
            "ke_decay_rate": kfit, "ke_decay_rate_error": abs(kfit - 2 * b) / abs(2 * b),
            "decay_rate": fit, "decay_rate_exact": b, "decay_rate_error": abs(fit - b) / abs(b)}


def vortex_params(Re: float) -> dict:
    """The physics parameters of the periodic Taylor-Green vortices (taylor_green; taylor_green_3d at Re = 1600)."""
    return {"Re": Param(Re, "Reynolds number (U = L = 1, nu = 1 / Re)", float, gt=0.0),
            "c0": Param(10.0, "artificial sound speed (10 U)", float, gt=0.0),
            "gamma": Param(7.0, "EOS exponent", float, gt=0.0),
            "alpha": Param(0.0, "Monaghan artificial viscosity", float, low=0.0),
            "diffusion": Param("none", "none, molteni or antuono", str, choices=DIFFUSION),
            "p_bg": Param(0.0, "background pressure (keeps p > 0 against the tensile instability)", float, low=0.0),
            "shifting": Param(True, "delta+ particle shifting (regularises the Lagrangian particle distribution)",
                              bool),
            "density": Param("continuity", "continuity or summation", str, choices=("continuity", "summation"))}


TAYLOR_GREEN = CaseSpec(
    name="taylor_green", scheme="wcsph",
    validation=Validation(0.05, "analytic: the exact decay exp(-8 pi^2 t / Re) (Taylor & Green 1937); bound 5 % of "
                                "the velocity field at dx = 1/20", quick=(0.1, 0.07, 0.05), full=(0.04, 0.02, 0.01),
                          sensitivity=0.25,
                          sensitivity_source="the shifted particles' motion is chaotic at 10-20 particles a side: "
                                             "initial positions moved by 1e-13 dx (jitter=1e-13, seeds 0 and 3) "
                                             "give velocity_l1_vector 0.1695 / 0.1624 against 0.1636 at dx 0.1 and "
                                             "0.0246 / 0.0263 against 0.0301 at dx 0.05 (identical to 1e-8 at "
                                             "0.07; CPU float64), every one within the tolerance"),
    units=("nondimensional: lengths in the vortex period L (the unit box), velocities in the peak speed U, "
           "densities in rho0; L = U = rho0 = 1, times in L / U"),
    summary="2-D periodic Taylor-Green vortex, exact decay exp(-8 pi^2 t / Re)",
    params={"dx": (0.02, "particle spacing"), "t_end": (1.0, "end time"), **vortex_params(100.0),
            "graded": Param(1.0, "> 1: variable resolution (graded lattice, spacing ratio), h_i from the volume",
                            float, low=1.0)},
    check=lambda p: check_fits("taylor_green", p["dx"], 1.0, "the periodic box"),
    setup=_tg_setup, errors=_tg_errors,
    error_names=("velocity_l1_vector", "velocity_l1", "velocity_linf", "kinetic_energy_error", "ke_decay_rate_error",
                 "decay_rate_error"),
    measure_names=("decay_rate", "decay_rate_exact", "ke_decay_rate"), primary="velocity_l1_vector",
    reference="Taylor & Green (1937); PySPH taylor_green.py; docs/theory.md §5")


def poiseuille_series(y, t, F, nu, L, terms=200):
    u = F / (2 * nu) * y * (L - y)
    for k in range(terms):
        n = 2 * k + 1
        u -= 4 * F * L**2 / (nu * np.pi**3 * n**3) * np.sin(n * np.pi * y / L) \
            * np.exp(-(n**2) * np.pi**2 * nu * t / L**2)
    return u


def _pf_setup(p):
    dx = float(p["dx"])
    L = float(p["L"])
    Lx = max(8 * dx * 1.3 * 2 / 2, 0.4 * L)
    Lx = dx * np.ceil(Lx / dx)
    fluid = block([0, 0], [Lx, L], dx, 2)
    layers = 3
    lower = block([0, -layers * dx], [Lx, 0], dx, 2)
    upper = block([0, L], [Lx, L + layers * dx], dx, 2)
    walls = np.concatenate([lower, upper])
    F, nu = float(p["F"]), float(p["nu"])
    umax = F * L**2 / (8 * nu)
    c0 = max(float(p["c0"]), 10 * umax, np.sqrt(nu * umax / (L * 0.01)), np.sqrt(F * L / 0.01))
    box = np.array([[0.0, Lx], [-10 * L, 10 * L]])
    fluid = jitter_positions(fluid, p, box, (True, False))
    return WCSPHSetup(2, fluid, np.zeros_like(fluid), 1.0, dx, wall_x=walls, box=box, periodic=(True, False),
                      gravity=[F, 0.0], nu=nu, c0=c0, diffusion="none", reference={"umax": umax},
                      container=[[-np.inf, np.inf], [0.0, L]])


def _pf_errors(res, p):
    L, F, nu = float(p["L"]), float(p["F"]), float(p["nu"])
    y = res.fields["x"][:, 1]
    ue = poiseuille_series(y, res.time, F, nu, L)
    umax = F * L**2 / (8 * nu)
    return {"velocity_l2": float(np.sqrt(np.mean((res.fields["velocity"][:, 0] - ue) ** 2)) / umax),
            "centreline_velocity": float(np.interp(L / 2, np.sort(y), res.fields["velocity"][np.argsort(y), 0])),
            "centreline_exact": float(poiseuille_series(np.array([L / 2]), res.time, F, nu, L)[0])}


POISEUILLE = CaseSpec(
    name="poiseuille", scheme="wcsph",
    validation=Validation(0.01, "analytic: the start-up series solution (Morris, Fox & Zhu 1997); bound 1 %",
                          quick=(0.1, 1 / 15, 0.05), full=(0.05, 0.025, 0.0125)),
    units=("nondimensional: lengths in the channel width L, densities in rho0, "
           "the viscosity nu and body force F as given; L = nu = rho0 = 1 by default, times in L^2 / nu"),
    summary="start-up Poiseuille flow between no-slip plates (periodic in x), series solution",
    params={"dx": (0.05, "particle spacing"), "t_end": (0.5, "end time"),
            "L": Param(1.0, "channel width", float, gt=0.0),
            "F": Param(8.0, "body force (peak velocity F L^2 / 8 nu; it drives the case)", float, gt=0.0),
            "nu": Param(1.0, "kinematic viscosity", float, gt=0.0),
            "c0": Param(10.0, "minimum sound speed (raised by the Morris bounds)", float, gt=0.0)},
    check=lambda p: (check_fits("poiseuille", p["dx"], p["L"], "the channel width L"),
                     check_divides("poiseuille", p["dx"], p["L"], "the channel width L")),
    setup=_pf_setup, errors=_pf_errors, error_names=("velocity_l2",),
    measure_names=("centreline_velocity", "centreline_exact"),
    reference="Morris, Fox & Zhu (1997); docs/theory.md §5")


def couette_series(y, t, V0, nu, L, terms=200):
    u = V0 * y / L
    for n in range(1, terms + 1):
        u += 2 * V0 / (n * np.pi) * (-1) ** n * np.sin(n * np.pi * y / L) * np.exp(-nu * n**2 * np.pi**2 * t / L**2)
    return u


def _cf_setup(p):
    dx = float(p["dx"])
    L, V0, nu = float(p["L"]), float(p["V0"]), float(p["nu"])
    Lx = dx * np.ceil(0.4 * L / dx)
    fluid = block([0, 0], [Lx, L], dx, 2)
    lower = block([0, -3 * dx], [Lx, 0], dx, 2)
    upper = block([0, L], [Lx, L + 3 * dx], dx, 2)
    walls = np.concatenate([lower, upper])
    wall_v = np.zeros_like(walls)
    wall_v[len(lower):, 0] = V0  # the upper plate slides at V0
    c0 = max(float(p["c0"]), 10 * V0, np.sqrt(nu * V0 / (L * 0.01)))
    box = np.array([[0.0, Lx], [-10 * L, 10 * L]])
    fluid = jitter_positions(fluid, p, box, (True, False))
    return WCSPHSetup(2, fluid, np.zeros_like(fluid), 1.0, dx, wall_x=walls, wall_v=wall_v, box=box,
                      periodic=(True, False), nu=nu, c0=c0, container=[[-np.inf, np.inf], [0.0, L]])


def _cf_errors(res, p):
    L, V0, nu = float(p["L"]), float(p["V0"]), float(p["nu"])
    y = res.fields["x"][:, 1]
    ue = couette_series(y, res.time, V0, nu, L)
    return {"velocity_l2": float(np.sqrt(np.mean((res.fields["velocity"][:, 0] - ue) ** 2)) / V0)}


COUETTE = CaseSpec(
    name="couette", scheme="wcsph",
    validation=Validation(0.01, "analytic: the start-up series solution; bound 1 %",
                          quick=(1 / 14, 0.05, 1 / 28), full=(0.05, 0.025, 0.0125)),
    units=("nondimensional: lengths in the gap L, velocities in the plate speed V0, densities in rho0; "
           "L = V0 = nu = rho0 = 1 by default, times in L^2 / nu"),
    summary="start-up Couette flow (upper plate sliding at V0, periodic in x), series solution",
    params={"dx": (0.05, "particle spacing"), "t_end": (0.3, "end time"),
            "L": Param(1.0, "gap", float, gt=0.0),
            "V0": Param(1.0, "plate velocity (it drives the case)", float, gt=0.0),
            "nu": Param(1.0, "kinematic viscosity", float, gt=0.0),
            "c0": Param(10.0, "minimum sound speed", float, gt=0.0)},
    check=lambda p: (check_fits("couette", p["dx"], p["L"], "the gap L"),
                     check_divides("couette", p["dx"], p["L"], "the gap L")),
    setup=_cf_setup, errors=_cf_errors, error_names=("velocity_l2",), reference="docs/theory.md §5 (Couette start-up)")


CASES = [TAYLOR_GREEN, POISEUILLE, COUETTE]
