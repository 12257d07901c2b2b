"""The sph_ale scheme (issue 18): conservation of one right-hand side, the 1-D Riemann solvers against independent
solutions, short Taylor-Green and hydrostatic runs, refusals.

- One SPH-ALE right-hand side on a periodic jittered variable-h cloud (random velocities and densities, viscosity
  on, float64): total mass sum_i d(w rho)_i/dt and momentum sum_i d(w rho u)_i/dt vanish to round-off for every
  admissible flux operator, both Riemann solvers and both orders (the pair fluxes are antisymmetric bit for bit).
- The acoustic solver gives the linear star state; the exact Tait solver's star pressure solves the nonlinear
  equation f_L(p*) + f_R(p*) + u_R - u_L = 0 (checked against scipy's brentq on a formulation in p, written
  independently here); the acoustic and exact solutions differ at second order in the jump.
"""

import numpy as np
import pytest
from conftest import DEVICE
from scipy.optimize import brentq

import warp_sph
from warp_sph import CaseSpec
from warp_sph import InputError

from warp_sph_schemes import sph_ale
from warp_sph_schemes.sph_ale import star_state

FLUX_OPERATORS = ["conservative", "renormalised_conservative", "lacome", "lacome_consistent"]


def _cloud_setup(p):
    from warp_sph_schemes.wcsph import WCSPHSetup

    rng = np.random.default_rng(int(p["seed"]))
    n = 12
    g = warp_sph.graded_lattice(n, 2, ratio=1.4, periodic=True, jitter=0.25, seed=int(p["seed"]))
    x, vol = g.positions, g.volumes
    v = rng.uniform(-1.0, 1.0, x.shape)
    rho = 1.0 + 0.02 * rng.uniform(-1.0, 1.0, len(x))
    return WCSPHSetup(2, x, v, 1.0, 1.0 / n, box=np.array([[0.0, 1.0], [0.0, 1.0]]), periodic=(True, True),
                      nu=0.05, c0=10.0, fluid_rho=rho, fluid_m=rho * vol, variable_h=True)


@pytest.fixture(scope="module")
def cloud():
    case = CaseSpec(name="test_sph_ale_cloud", scheme="wcsph", summary="test", params={"dx": (1 / 12, ""),
                    "t_end": (1.0, "")}, setup=_cloud_setup, errors=lambda r, p: {})
    warp_sph.register_case(case)
    yield case.name
    warp_sph.unregister_case(case.name)


@pytest.mark.parametrize("op", FLUX_OPERATORS)
@pytest.mark.parametrize("riemann,order", [("acoustic", 2), ("exact", 1)])
def test_one_rhs_conserves_mass_and_momentum(cloud, op, riemann, order):
    s = sph_ale.build_solver(cloud, operators={"flux": op}, riemann=riemann, order=order, dissipation="full",
                             device=DEVICE)
    nf = s.nf
    dm = s.dm.numpy()[:nf]
    dP = s.dP.numpy()[:nf, :2]
    # every term is exchanged between pairs: the sums vanish to round-off of the terms' magnitude
    assert np.abs(dm).max() > 1e-3 and np.abs(dP).max() > 1e-2  # the fluxes are not trivially zero
    assert abs(dm.sum()) <= 1e-13 * np.abs(dm).sum()
    assert np.all(np.abs(dP.sum(axis=0)) <= 1e-13 * np.abs(dP).sum(axis=0))
    # the volume rate is the divergence of v0: not conserved, but of the size of w |div u|
    assert np.abs(s.dw.numpy()[:nf]).max() > 0


# ------------------------------------------------------------------------------------------- Riemann solvers

C0, RHO0, GAMMA = 10.0, 1.0, 7.0
B = RHO0 * C0**2 / GAMMA


def _p(rho):
    return B * ((rho / RHO0) ** GAMMA - 1.0)


def _rho(p):
    return RHO0 * (p / B + 1.0) ** (1.0 / GAMMA)


def _c(rho):
    return C0 * (rho / RHO0) ** ((GAMMA - 1) / 2)


def _f(p, rK):
    """The velocity change across the wave of side K at star pressure p, written in p (independent of the
    solver's formulation in rho)."""
    pK, rs = _p(rK), _rho(p)
    if p > pK:
        return np.sqrt((p - pK) * (1.0 / rK - 1.0 / rs))
    return 2.0 / (GAMMA - 1.0) * (_c(rs) - _c(rK))


def _exact_reference(rL, uL, rR, uR):
    F = lambda p: _f(p, rL) + _f(p, rR) + uR - uL  # noqa: E731
    ps = brentq(F, -B * 0.999, 50 * B, xtol=1e-14, rtol=1e-15, maxiter=500)
    return 0.5 * (uL + uR) + 0.5 * (_f(ps, rR) - _f(ps, rL)), ps


STATES = [  # (rho_L, u_L, rho_R, u_R): two shocks, two rarefactions, shock + rarefaction, strong compression
    (1.0, 0.5, 1.0, -0.5), (1.0, -0.3, 1.0, 0.4), (1.02, 0.1, 0.99, 0.2), (1.005, 0.0, 1.0, 0.0),
    (1.0, 3.0, 1.01, -2.0), (0.97, -1.0, 1.03, 0.5)]


def test_exact_tait_solver_against_an_independent_solve():
    rL, uL, rR, uR = (np.array(c) for c in zip(*STATES))
    us, ps, rs = star_state("exact", rL, uL, rR, uR, c0=C0, rho0=RHO0, gamma=GAMMA)
    for k, st in enumerate(STATES):
        u_ref, p_ref = _exact_reference(*st)
        assert abs(ps[k] - p_ref) <= 1e-9 * B, (st, ps[k], p_ref)
        assert abs(us[k] - u_ref) <= 1e-9 * C0, (st, us[k], u_ref)
        assert abs(rs[k] - _rho(p_ref)) <= 1e-10
    # swapping the states and the direction: -u*, the same p* (bit for bit: exactly antisymmetric fluxes)
    us2, ps2, _ = star_state("exact", rR, -uR, rL, -uL, c0=C0, rho0=RHO0, gamma=GAMMA)
    assert np.array_equal(us2, -us) and np.array_equal(ps2, ps)


def test_acoustic_solver_gives_the_linear_star_state():
    rL, uL, rR, uR = (np.array(c) for c in zip(*STATES))
    us, ps, rs = star_state("acoustic", rL, uL, rR, uR, c0=C0, rho0=RHO0, gamma=GAMMA)
    Z = 0.5 * (rL * _c(rL) + rR * _c(rR))
    pL, pR = _p(rL), _p(rR)
    assert np.allclose(us, 0.5 * (uL + uR) + (pL - pR) / (2 * Z), rtol=0, atol=1e-12)
    assert np.allclose(ps, 0.5 * (pL + pR) + 0.5 * Z * (uL - uR), rtol=0, atol=1e-10)
    assert np.allclose(rs, _rho(ps), rtol=0, atol=1e-12)
    # the linearisation is exact to first order: its difference from the exact star state falls as the jump^2
    errs = []
    for eps in (0.04, 0.02, 0.01):
        ua, pa, _ = star_state("acoustic", 1.0 + eps, eps * C0, 1.0, -eps * C0, c0=C0, rho0=RHO0, gamma=GAMMA)
        ue, pe, _ = star_state("exact", 1.0 + eps, eps * C0, 1.0, -eps * C0, c0=C0, rho0=RHO0, gamma=GAMMA)
        errs.append(abs(pa[0] - pe[0]) / B)
    assert 3.0 < errs[0] / errs[1] < 5.0 and 3.0 < errs[1] / errs[2] < 5.0, errs


# ---------------------------------------------------------------------------------------------------- runs


def test_taylor_green_short():
    # dx = 1/16 to t = 0.1, order 2 with the delta+ shift as transport velocity: velocity_l1 below 0.05 (before the
    # shift was in: 0.037 at t = 0.1 and 0.68 at t = 0.5, the unshifted Lagrangian particles' collapse, which wcsph
    # without shifting shows too; with it 0.048 at t = 0.5, wcsph 0.127; docs/sph-ale.md). Order 1: 0.073 at t = 0.1
    r = sph_ale.simulate("taylor_green", dx=1 / 16, t_end=0.1, device=DEVICE)
    assert r.status == "ok"
    assert r.errors["velocity_l1"] < 0.05, r.errors
    d = r.diagnostics
    assert abs(d["mass"][-1] - d["mass"][0]) <= 1e-12 * d["mass"][0]  # mass exchanged by fluxes only
    assert abs(d["momentum_x"][-1]) < 1e-12 and abs(d["momentum_y"][-1]) < 1e-12
    assert r.summary["case_terms_not_used"] == {} and "shifting (transport velocity)" in r.summary["passes"]


def test_hydrostatic_short():
    # dx = 0.1 to t = 2 (gravity ramped over t = 1): pressure_l2 0.017, max |u| 0.005 (0.5 % of sqrt(g H)); the
    # bounds leave a factor 2 (a tank that does not hold the column, or a wall that leaks mass, moves at O(0.1))
    r = sph_ale.simulate("hydrostatic", dx=0.1, t_end=2.0, device=DEVICE)
    assert r.status == "ok"
    assert r.errors["pressure_l2"] < 0.035, r.errors
    assert r.errors["max_velocity"] < 0.01, r.errors


def test_hydrostatic_error_floor_is_the_flux_operators_first_moment():
    # the default flux operator `conservative` carries the lattice's first-moment deficit (0.974 at h = 1.3 dx) into
    # the pressure flux: pressure_l2 stalls at 1.5 % (0.0150 at dx 0.05 and 0.025, t = 5); the renormalised one
    # removes it (dx 0.05, t = 3: 0.0150 against 0.0064, measured; 0.0035 at dx 0.025, t = 5). Bounds: the floor
    # above 1.2 % (a flux that lost the bias some other way would fall below), the ratio below 0.6 (a
    # renormalisation not applied in the flux gives ~1), docs/sph-ale.md
    err = {f: sph_ale.simulate("hydrostatic", dx=0.05, t_end=3.0, operators={"flux": f}, device=DEVICE)
           .errors["pressure_l2"] for f in ("conservative", "renormalised_conservative")}
    assert err["conservative"] > 0.012, err
    assert err["renormalised_conservative"] < 0.6 * err["conservative"], err


# ------------------------------------------------------------------------------------------------ refusals


@pytest.mark.parametrize("given,words", [
    ({"operators": {"flux": "classic"}}, ["'classic' cannot serve as the flux operator", "adjoint 'conservative'"]),
    ({"operators": {"flux": "renormalised"}}, ["antisymmetric pair gradient", "'renormalised_conservative'"]),
    ({"operators": {"reconstruction": "lacome"}}, ["reconstruction operator 'lacome'", "'renormalised'"]),
    ({"riemann": "hllc"}, ["parameter riemann", "'acoustic' or 'exact'"]),
    ({"integrator": "verlet"}, ["parameter integrator", "predictor_corrector"]),
    ({"dissipation": "none"}, ["parameter dissipation", "'limited'"]),
])
def test_refusals(given, words):
    kw = dict(given)
    ops = kw.pop("operators", None)
    with pytest.raises(InputError) as e:
        sph_ale.build_solver("taylor_green", operators=ops, dx=1 / 8, **kw)
    for w in words:
        assert w in str(e.value), str(e.value)


def test_refuses_a_case_of_another_scheme():
    with pytest.raises(InputError, match="case 'stoker' is a case of scheme 'shallow_water'"):
        sph_ale.build_solver("stoker")


def test_wall_mirror_across_the_normal_has_no_friction_along_a_free_slip_wall(dam_break_without_normals):
    """wall_mirror=normal: a fluid row sliding along the floor at t = 0 (uniform u, fluid pressure 0, the walls'
    pressure from the gravity term) meets no Riemann jump at the wall pairs, so the floor's force on the bottom row
    has no component along the floor (the floor lattice and its pressures are symmetric about the row's middle
    particles); the pair-direction mirror (wall_mirror=pair) gives a friction against the motion. For a velocity
    into the floor both mirrors are the same reflection (identical rates away from the left wall, along which
    that velocity slides). auto picks normal for the dam break; refused at no-slip walls and where the case
    gives no normals."""
    def rates(mirror, u):
        s = sph_ale.build_solver("dam_break", dx=0.1, shifting=False, wall_mirror=mirror, device=DEVICE)
        v = s.v.numpy()
        v[: s.nf, :2] = u
        s.v.assign(v)
        s.P.assign(v * s.m.numpy()[:, None])
        s.rates()
        x = s.x.numpy()[: s.nf]
        # the bottom row's middle, whose wall neighbours (to 0.26 a) see the full column (their pressure varies
        # along the floor near the corner and past the column's edge)
        row = np.flatnonzero((x[:, 1] < 0.1) & (x[:, 0] > 0.4) & (x[:, 0] < 0.6))
        return s, s.dP.numpy()[: s.nf][row, :2].astype(np.float64), s.dP.numpy()[: s.nf, :2].astype(np.float64)

    s_n, along_n, _ = rates("normal", (1.0, 0.0))
    _, along_p, _ = rates("pair", (1.0, 0.0))
    assert s_n.wall_mirror == "normal" and len(along_n) == 2
    scale = np.abs(along_n[:, 1]).max()  # the floor's normal force (its pressure) on the row
    assert scale > 0
    np.testing.assert_allclose(along_n[:, 0], 0.0, atol=1e-12 * scale)
    assert np.all(along_p[:, 0] < -1e-3 * scale)  # the pair mirror: a friction against u
    s, _, into_n = rates("normal", (0.0, -1.0))
    _, _, into_p = rates("pair", (0.0, -1.0))
    floor_only = s.x.numpy()[: s.nf, 0] > 0.3  # beyond the left wall's reach (that wall sees u along it)
    np.testing.assert_allclose(into_n[floor_only], into_p[floor_only], rtol=0, atol=1e-12 * np.abs(into_p).max())
    assert not np.allclose(into_n[~floor_only], into_p[~floor_only])  # along the left wall they differ
    assert sph_ale.build_solver("dam_break", dx=0.1, device=DEVICE).wall_mirror == "normal"
    assert sph_ale.build_solver("poiseuille", dx=0.1, device=DEVICE).wall_mirror == "pair"
    with pytest.raises(InputError, match="wall_mirror=normal .* has no-slip walls"):
        sph_ale.build_solver("poiseuille", dx=0.1, wall_mirror="normal", device=DEVICE)
    assert sph_ale.build_solver("dam_break_3d", dx=0.1, w=0.6, device=DEVICE).wall_mirror == "normal"
    with pytest.raises(InputError, match="has no walls"):
        sph_ale.build_solver("taylor_green", dx=0.1, wall_mirror="normal", device=DEVICE)
    assert sph_ale.build_solver(dam_break_without_normals, dx=0.1, device=DEVICE).wall_mirror == "pair"
    with pytest.raises(InputError, match="gives no wall normals"):
        sph_ale.build_solver(dam_break_without_normals, dx=0.1, wall_mirror="normal", device=DEVICE)


@pytest.mark.parametrize("skin", [0.0, 0.15])
def test_restart_with_the_normal_mirror_is_bit_identical(tmp_path, skin):
    """The wall normals follow the walls through the cell sorts; a restart rebuilds them in the restored order
    (a mutant that keeps the set-up order gives other numbers after the first sort), and the neighbour list at its
    restored reference positions."""
    kw = dict(dx=0.1, t_end=0.12, reorder_every=20, diag_every=10, device=DEVICE, neighbour_skin=skin)
    full = sph_ale.simulate("dam_break", **kw)
    ck = str(tmp_path / "ck.h5")
    part = sph_ale.simulate("dam_break", checkpoint=ck, max_steps=150, **kw)
    assert part.steps == 150 and part.time < full.time and full.summary["cell_sorts"] >= 3
    rest = warp_sph.simulate("dam_break", restart=ck, max_steps=0)
    assert rest.steps == full.steps and rest.time == full.time
    for k in ("x", "velocity", "density"):
        assert np.array_equal(rest.fields[k], full.fields[k]), k
