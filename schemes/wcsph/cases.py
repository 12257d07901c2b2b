"""Verification cases of the weakly-compressible scheme (docs/theory.md §5).

taylor_green   2-D periodic vortex, Re = 100: velocity_l1 (PySPH's definition), decay_rate, decay_rate_error
hydrostatic    tank with walls and (ramped) gravity: pressure_l2 against rho0 g (H - y), max_velocity
poiseuille     periodic channel between no-slip plates with a body force: velocity_l2 against the start-up series
couette        periodic channel, upper plate sliding: velocity_l2 against the start-up series
dam_break      column a x 2a in a closed tank: front_error against Martin & Moyce (T <= 3)
dam_break_viscous  the same at Re = 313 (alpha = 0, nu = 0.01): front and wall depth against a converged run
"""

import dataclasses

import numpy as np

from warp_sph.errors import InputError
from warp_sph.simulation import CaseSpec, Param
from .setup import WCSPHSetup, block, wall_normals, walls_around

DIFFUSION = ("none", "molteni", "antuono")


def _fits(name: str, dx: float, length: float, what: str, across: int = 4) -> None:
    """Refuse a dx that leaves fewer than `across` particles over a length of the domain."""
    if dx * across > length * (1 + 1e-12):
        raise InputError(f"dx = {dx:g} is too large for case {name!r}: {what} is {length:g}, which holds fewer "
                         f"than {across} particles; use dx <= {length / across:g}")



def _jitter(x, p, box=None, periodic=False):
    j = float(p["jitter"])
    if j:
        rng = np.random.default_rng(int(p["seed"]))
        x = x + rng.uniform(-j, j, x.shape) * float(p["dx"])
        if periodic:
            x = box[:, 0] + np.mod(x - box[:, 0], box[:, 1] - box[:, 0])
    return x


# -------------------------------------------------------------------------------------------- Taylor-Green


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
        from warp_sph import graded_lattice

        g = graded_lattice(int(round(1.0 / dx)), 2, ratio=ratio, periodic=True)
        x, vols = g.positions, g.volumes
    else:
        x = _jitter(block([0, 0], [1, 1], dx, 2), p, box, True)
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
    summary="2-D periodic Taylor-Green vortex, exact decay exp(-8 pi^2 t / Re)",
    params={"dx": (0.02, "particle spacing"), "t_end": (1.0, "end time"), **vortex_params(100.0),
            "graded": Param(1.0, "> 1: variable resolution (graded lattice, spacing ratio), h_i from the volume",
                            float, low=1.0)},
    check=lambda p: _fits("taylor_green", p["dx"], 1.0, "the periodic box"),
    setup=_tg_setup, errors=_tg_errors,
    error_names=("velocity_l1_vector", "velocity_l1", "velocity_linf", "kinetic_energy_error", "ke_decay_rate_error",
                 "decay_rate_error"),
    measure_names=("decay_rate", "decay_rate_exact", "ke_decay_rate"), primary="velocity_l1_vector",
    reference="Taylor & Green (1937); PySPH taylor_green.py; docs/theory.md §5")


# --------------------------------------------------------------------------------------------- hydrostatic


def _hs_setup(p):
    dx = float(p["dx"])
    Lx, H, g = float(p["Lx"]), float(p["H"]), float(p["g"])
    fluid = block([0, 0], [Lx, H], dx, 2)
    layers = 3
    walls = walls_around([0, 0], [Lx, H + 0.2 * H], dx, layers, 2, ("left", "right", "bottom"))
    c0 = float(p["c0"]) * np.sqrt(g * H)
    U = np.sqrt(g * H)
    nu = U * float(p["Ly"]) / float(p["Re"]) if float(p["Re"]) > 0 else 0.0
    shifting = bool(p.get("shifting", False))  # hydrostatic_3d has no such parameter
    return WCSPHSetup(2, fluid, np.zeros_like(fluid), 1.0, dx, wall_x=walls, gravity=[0.0, -g], nu=nu,
                      alpha=float(p["alpha"]), c0=c0, diffusion=p["diffusion"], gravity_ramp=float(p["t_damp"]),
                      reference={"H": H, "g": g}, shifting=shifting, free_surface=shifting)


def compressible_column(H: float, g: float, c0: float, gamma: float = 7.0, rho0: float = 1.0):
    """The Tait column at rest holding the mass of a column of height H at rho0: its height H' < H and its
    pressure p(depth z) = B [(1 + (gamma - 1) rho0 g z / (gamma B))^(gamma/(gamma-1)) - 1], B = rho0 c0^2 / gamma
    (from dp/dz = g rho(p), rho = rho0 (1 + p/B)^(1/gamma); the bottom pressure is the weight, rho0 g H)."""
    B = rho0 * c0**2 / gamma
    k = gamma / (gamma - 1.0)

    def p_of(z):
        return B * ((1.0 + rho0 * g * np.asarray(z) / (k * B)) ** k - 1.0)

    # p(H') = rho0 g H: invert the closed form
    Hc = k * B / (rho0 * g) * ((1.0 + rho0 * g * H / B) ** (1.0 / k) - 1.0)
    return Hc, p_of


def _hs_errors(res, p):
    """pressure_l2: RMS of p - p_ref over the fluid particles, relative to rho0 g H, against the compressible
    Tait column holding the same mass (height H' < H: the column is compressed by its weight, 0.4 % at
    c0 = 10 sqrt(g H)); pressure_l2_nominal: the same against rho0 g (H - y) (the incompressible column, PySPH's
    reference), which carries that compression as a bias that no refinement removes."""
    H, g = float(p["H"]), float(p["g"])
    y = res.fields["x"][:, 1]
    pres = res.fields["pressure"]
    Hc, p_of = compressible_column(H, g, float(p["c0"]) * np.sqrt(g * H))
    err = pres - p_of(Hc - y)
    nominal = pres - 1.0 * g * (H - y)
    return {"pressure_l2": float(np.sqrt(np.mean(err**2)) / (1.0 * g * H)),
            "pressure_l2_nominal": float(np.sqrt(np.mean(nominal**2)) / (1.0 * g * H)),
            "max_velocity": float(np.max(np.linalg.norm(res.fields["velocity"], axis=1))),
            "column_height_exact": float(Hc)}


#: the hydrostatic tank's parameters (hydrostatic_3d adds its width)
HYDROSTATIC_PARAMS = {
    "dx": (0.05, "particle spacing"), "t_end": (5.0, "end time"),
    "Lx": Param(2.0, "tank width", float, gt=0.0),
    "Ly": Param(1.0, "tank height (viscosity scale)", float, gt=0.0),
    "H": Param(0.9, "water depth", float, gt=0.0),
    "g": Param(1.0, "gravity (it drives the case)", float, gt=0.0),
    "c0": Param(10.0, "sound speed / sqrt(g H)", float, gt=0.0),
    "Re": Param(100.0, "Reynolds number for nu = U Ly / Re (0: inviscid)", float, low=0.0),
    "alpha": Param(0.0, "artificial viscosity", float, low=0.0),
    "diffusion": Param("antuono", "density diffusion: none, molteni or antuono", str, choices=DIFFUSION),
    "t_damp": Param(1.0, "gravity ramp time (0: no ramp)", float, low=0.0)}


#: delta+ shifting in the free-surface cases: off in the tank at rest (nothing to regularise; with it the tank
#: drifts, docs/validation.md §2.9), on in the dam break (without it the renormalised divergence lets particles
#: through the floor after the impact and the default pair fails at dx 0.02: §2.3)
SURFACE_SHIFTING = Param(False, "delta+ particle shifting, normal part removed over the free-surface band (with "
                                "shifting_correction = taylor: the ALE correction of the shifted fields)", bool)
DAM_BREAK_SHIFTING = dataclasses.replace(SURFACE_SHIFTING, default=True)


HYDROSTATIC = CaseSpec(
    name="hydrostatic", scheme="wcsph",
    summary="water at rest in a tank (Adami 2012 §6): pressure against rho0 g (H - y), spurious velocity",
    params={**HYDROSTATIC_PARAMS, "shifting": SURFACE_SHIFTING},
    check=lambda p: (_fits("hydrostatic", p["dx"], p["H"], "the water depth H"),
                     _fits("hydrostatic", p["dx"], p["Lx"], "the tank width Lx")),
    setup=_hs_setup, errors=_hs_errors, error_names=("pressure_l2", "pressure_l2_nominal", "max_velocity"),
    measure_names=("column_height_exact",), primary="pressure_l2",
    reference="Adami, Hu & Adams (2012); PySPH hydrostatic_tank.py")


# ---------------------------------------------------------------------------------------------- Poiseuille


def poiseuille_series(y, t, F, nu, L, terms=200):
    u = F / (2 * nu) * y * (L - y)
    for k in range(terms):
        n = 2 * k + 1
        u -= 4 * F * L**2 / (nu * np.pi**3 * n**3) * np.sin(n * np.pi * y / L) * np.exp(-(n**2) * np.pi**2 * nu * t / L**2)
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
    return WCSPHSetup(2, fluid, np.zeros_like(fluid), 1.0, dx, wall_x=walls, box=box, periodic=(True, False),
                      gravity=[F, 0.0], nu=nu, c0=c0, diffusion="none", reference={"umax": umax})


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
    summary="start-up Poiseuille flow between no-slip plates (periodic in x), series solution",
    params={"dx": (0.05, "particle spacing"), "t_end": (0.5, "end time"),
            "L": Param(1.0, "channel width", float, gt=0.0),
            "F": Param(8.0, "body force (peak velocity F L^2 / 8 nu; it drives the case)", float, gt=0.0),
            "nu": Param(1.0, "kinematic viscosity", float, gt=0.0),
            "c0": Param(10.0, "minimum sound speed (raised by the Morris bounds)", float, gt=0.0)},
    check=lambda p: _fits("poiseuille", p["dx"], p["L"], "the channel width L"),
    setup=_pf_setup, errors=_pf_errors, error_names=("velocity_l2",),
    measure_names=("centreline_velocity", "centreline_exact"),
    reference="Morris, Fox & Zhu (1997); docs/theory.md §5")


# ------------------------------------------------------------------------------------------------- Couette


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
    return WCSPHSetup(2, fluid, np.zeros_like(fluid), 1.0, dx, wall_x=walls, wall_v=wall_v, box=box,
                      periodic=(True, False), nu=nu, c0=c0)


def _cf_errors(res, p):
    L, V0, nu = float(p["L"]), float(p["V0"]), float(p["nu"])
    y = res.fields["x"][:, 1]
    ue = couette_series(y, res.time, V0, nu, L)
    return {"velocity_l2": float(np.sqrt(np.mean((res.fields["velocity"][:, 0] - ue) ** 2)) / V0)}


COUETTE = CaseSpec(
    name="couette", scheme="wcsph",
    summary="start-up Couette flow (upper plate sliding at V0, periodic in x), series solution",
    params={"dx": (0.05, "particle spacing"), "t_end": (0.3, "end time"),
            "L": Param(1.0, "gap", float, gt=0.0),
            "V0": Param(1.0, "plate velocity (it drives the case)", float, gt=0.0),
            "nu": Param(1.0, "kinematic viscosity", float, gt=0.0),
            "c0": Param(10.0, "minimum sound speed", float, gt=0.0)},
    check=lambda p: _fits("couette", p["dx"], p["L"], "the gap L"),
    setup=_cf_setup, errors=_cf_errors, error_names=("velocity_l2",), reference="docs/theory.md §5 (Couette start-up)")


# ----------------------------------------------------------------------------------------------- dam break

#: Martin & Moyce (1952), n^2 = 2, a = 2.25 in: (T, Z) with T = t sqrt(2 g / a), Z = front / a (docs/theory.md §5)
MARTIN_MOYCE = np.array([(0.832, 1.217), (1.219, 1.474), (1.997, 2.292), (2.547, 2.995), (3.345, 4.134),
                         (4.034, 4.944), (4.418, 5.881), (5.091, 6.980), (5.685, 7.945), (6.306, 8.966)])
#: Martin & Moyce (1952), n^2 = 2, a = 1.125 in
MARTIN_MOYCE_SMALL = np.array([(0.849, 1.245), (1.212, 1.443), (1.602, 1.884), (2.283, 2.689), (2.950, 3.728),
                               (3.598, 4.528), (3.905, 4.999), (4.592, 5.841), (4.961, 6.271), (5.316, 6.717)])
#: Koshizuka & Oka (1996), column L x 2L: z/L against t sqrt(2 g / L)
KOSHIZUKA_OKA = np.array([(0.381, 1.111), (0.769, 1.252), (1.153, 1.505), (1.537, 1.892), (1.935, 2.241),
                          (2.323, 2.615), (2.719, 3.003), (3.096, 3.624)])
#: the times at which the dam break reports its front and residual column height (for a converged reference)
DB_TIMES = (1.0, 2.0, 3.0)


def _db_setup(p):
    dx = float(p["dx"])
    a, g = float(p["a"]), float(p["g"])
    fluid = block([0, 0], [a, 2 * a], dx, 2)
    tank = float(p["tank"]) * a
    walls = walls_around([0, 0], [tank, tank], dx, 3, 2, ("left", "right", "bottom", "top"))
    c0 = float(p["c0"]) * np.sqrt(2 * g * 2 * a)
    shifting = bool(p.get("shifting", False))  # dam_break_3d has no such parameter
    return WCSPHSetup(2, fluid, np.zeros_like(fluid), 1000.0, dx, wall_x=walls, gravity=[0.0, -g],
                      nu=float(p["nu"]), alpha=float(p["alpha"]), c0=c0, diffusion=p["diffusion"], no_slip=False,
                      wall_clamp=True, reference={"a": a, "g": g}, shifting=shifting, free_surface=shifting,
                      wall_n=wall_normals(walls, [0.0, 0.0], [tank, tank]))


def _front_misfit(T, Z, ref, t_max):
    """max |Z(T_k) - Z_k| / Z_k over the reference points with T_k <= t_max (NaN where the run ends before the
    first one)."""
    ref = ref[ref[:, 0] <= min(t_max, T[-1])]
    return float(np.max(np.abs(np.interp(ref[:, 0], T, Z) - ref[:, 1]) / ref[:, 1])) if len(ref) else float("nan")


def _series(d, key, shape):
    """A diagnostics series, NaN where a restart from a checkpoint written before the measure existed lacks it."""
    values = np.asarray(d.get(key, []), dtype=float)
    return values if values.shape == shape else np.full(shape, np.nan)


def outside_tank(x, size) -> np.ndarray:
    """Boolean (N,): the particles of positions x (N, d) whose centre lies outside the tank [0, size] on some axis
    (size a number or one per axis): the `penetrated` measures count them. A centre past a face but short of the
    walls' first row (dx / 2 beyond it) is a particle pressed against the wall rather than through it: SPHERIC 2's
    `excursion` (tank_excursion) tells the two apart."""
    return np.any((x < 0.0) | (x > np.asarray(size)), axis=1)


def tank_excursion(x, size) -> float:
    """The largest distance [length] of a particle centre outside the tank [0, size] (0 when all are inside)."""
    x = np.asarray(x, dtype=float)
    return float(max(0.0, (-x).max(initial=0.0), (x - np.asarray(size)).max(initial=0.0)))


def _db_errors(res, p):
    """front_error: the front as the largest particle centre x (PySPH's), against Martin & Moyce's a = 2.25 in
    points with T <= 3; front_edge_error: the fluid edge (the largest centre x among the particles on the floor,
    y < 2.5 dx above the first row, + dx/2: the edge of the fluid, not the centre of its last particle) against
    both of Martin & Moyce's n^2 = 2 series (9 points with T <= 3); front_edge_error_ko: the same against
    Koshizuka & Oka (1996); measures front_T1..3 (edge), height_T1..3 (the residual column height at the left
    wall: the highest centre in the first column + dx/2; drops and particles detached above the column count) and
    column_T1..3 (the same column's top connected to the floor: the upper edge of the last occupied dx/2 bin below
    the first gap of two spacings) and depth_T1..3 (the water depth at the left wall: the fluid volume in the strip
    x < 0.1 a over the strip's width, each particle counted with the fraction of its cell inside; the surface is
    level at a free-slip wall, so this is the depth at the wall to O(0.01 a^2 h''), and it does not follow the
    one column of particles that touches the wall), all / a, at T = 1, 2, 3, for a converged reference;
    penetrated: the fluid particles whose centres lie outside the tank's walls (x or y < 0 or > the tank size) at
    the end, a wall leak that the front and height measures do not show; excursion: the deepest of them beyond a
    face, in dx (below 0.5: short of the walls' first row, a particle pressed against the wall rather than
    through it)."""
    a, g, dx = float(p["a"]), float(p["g"]), float(p["dx"])
    d = res.diagnostics
    T = d["t"] * np.sqrt(2 * g / a)
    Z = d["front_x"] / a
    edge = (d["front_floor_x"] + 0.5 * dx) / a
    height = (d["column_y"] + 0.5 * dx) / a
    column, depth = (_series(d, key, T.shape) / a for key in ("column_connected_y", "wall_depth"))
    out = {"T_end": float(T[-1]), "front_error": _front_misfit(T, Z, MARTIN_MOYCE, 3.0),
           "front_edge_error": _front_misfit(T, edge, np.concatenate([MARTIN_MOYCE, MARTIN_MOYCE_SMALL]), 3.0),
           "front_edge_error_ko": _front_misfit(T, edge, KOSHIZUKA_OKA, 3.0)}
    xy, size = np.asarray(res.fields["x"])[:, :2], float(p["tank"]) * a
    out["penetrated"] = int(outside_tank(xy, size).sum())
    out["excursion"] = tank_excursion(xy, size) / dx
    for k, Tk in enumerate(DB_TIMES, 1):
        ok = T[-1] >= Tk
        out[f"front_T{k}"] = float(np.interp(Tk, T, edge)) if ok else float("nan")
        out[f"height_T{k}"] = float(np.interp(Tk, T, height)) if ok else float("nan")
        out[f"column_T{k}"] = float(np.interp(Tk, T, column)) if ok else float("nan")
        out[f"depth_T{k}"] = float(np.interp(Tk, T, depth)) if ok else float("nan")
    return out


#: the dam break's parameters, errors and measures (dam_break_3d adds its width)
DAM_BREAK_PARAMS = {
    "dx": (0.03, "particle spacing"), "t_end": (0.7, "end time (T = t sqrt(2g/a) = 3.1)"),
    "a": Param(1.0, "column width", float, gt=0.0),
    "g": Param(9.81, "gravity (it drives the case)", float, gt=0.0),
    "tank": Param(4.0, "tank size / a (the column is 2a high)", float, gt=2.0),
    "c0": Param(10.0, "sound speed / sqrt(2 g 2a)", float, gt=0.0),
    "alpha": Param(0.1, "artificial viscosity", float, low=0.0),
    "nu": Param(0.0, "laminar viscosity", float, low=0.0),
    "diffusion": Param("molteni", "density diffusion: none, molteni or antuono", str, choices=DIFFUSION)}
DAM_BREAK_ERRORS = ("front_edge_error", "front_error", "front_edge_error_ko")
DAM_BREAK_MEASURES = ("T_end", "penetrated", "excursion") + tuple(
    f"{q}_T{k}" for q in ("front", "height", "column", "depth") for k in (1, 2, 3))


DAM_BREAK = CaseSpec(
    name="dam_break", scheme="wcsph",
    summary="2-D dam break, column a x 2a in a 4a tank: front against Martin & Moyce (1952)",
    params={**DAM_BREAK_PARAMS, "shifting": DAM_BREAK_SHIFTING},
    check=lambda p: _fits("dam_break", p["dx"], p["a"], "the column width a"),
    setup=_db_setup, errors=_db_errors, error_names=DAM_BREAK_ERRORS, measure_names=DAM_BREAK_MEASURES,
    primary="front_edge_error",
    reference="Martin & Moyce (1952); PySPH dam_break_2d.py; docs/theory.md §5")

#: the viscous dam break: the physical constants its reference was computed with (not parameters: another value
#: is another flow), Re = sqrt(g a) a / nu = 313
DB_VISCOUS = {"a": 1.0, "g": 9.81, "tank": 4.0, "c0": 10.0, "alpha": 0.0, "nu": 0.01}
#: its converged reference (docs/validation.md §2.3, "The viscous dam break"): the fluid edge on the floor and the
#: water depth at the left wall, / a, at T = 1, 2, 3; classic/conservative at dx = a / 200, shifting on, float64
#: (`warp-sph run dam_break_viscous --dx 0.005 --divergence classic --pressure-gradient conservative --set
#: neighbour_skin=0.15 --json`, 90 min on one CPU core); it differs from dx = a / 100 by <= 0.21 % on every value
#: and from the renormalised pair at a / 100 by <= 0.33 %
DB_VISCOUS_REFERENCE = {"front": (1.5384, 2.6466, 4.0003), "depth": (1.7945, 1.3398, 0.9362)}


def _dbv_setup(p):
    return _db_setup({**p, **DB_VISCOUS})


def _dbv_errors(res, p):
    """front_ref_error / depth_ref_error: the largest relative misfit of the fluid edge on the floor / the water
    depth at the wall (dam_break's front_T and depth_T) at T = 1, 2, 3 against the converged reference (NaN where
    the run ends before T = 3); the dam break's measures beside them."""
    m = _db_errors(res, {**p, **DB_VISCOUS})
    out = {q: m[q] for q in DAM_BREAK_MEASURES}
    for q in ("front", "depth"):
        got = np.array([m[f"{q}_T{k}"] for k in range(1, 4)])
        out[f"{q}_ref_error"] = float(np.max(np.abs(got / np.array(DB_VISCOUS_REFERENCE[q]) - 1.0)))
    return out


DAM_BREAK_VISCOUS = CaseSpec(
    name="dam_break_viscous", scheme="wcsph",
    summary="the dam break at a fixed viscosity (Re = 313, no artificial viscosity, free-slip walls): front and "
            "water depth at the wall against a converged reference",
    params={"dx": (0.02, "particle spacing"), "t_end": (0.69, "end time (T = t sqrt(2g/a) = 3.06)"),
            "diffusion": DAM_BREAK_PARAMS["diffusion"], "shifting": DAM_BREAK_SHIFTING},
    check=lambda p: _fits("dam_break_viscous", p["dx"], DB_VISCOUS["a"], "the column width a"),
    setup=_dbv_setup, errors=_dbv_errors, error_names=("front_ref_error", "depth_ref_error"),
    measure_names=DAM_BREAK_MEASURES, primary="front_ref_error",
    reference="a converged run of this code (docs/validation.md §2.3); the dam break's geometry")

CASES = [TAYLOR_GREEN, HYDROSTATIC, POISEUILLE, COUETTE, DAM_BREAK, DAM_BREAK_VISCOUS]
