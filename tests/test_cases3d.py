"""The 3-D validation cases of wcsph (schemes/wcsph/cases3d.py; docs/cases-3d.md): tiny CPU runs, float64.

The DNS comparison of taylor_green_3d (dissipation_l2, dissipation_peak_*) is tested on synthetic histories made
from the stored reference table itself (no run to t = 10: that takes minutes even at 12^3); the table is checked
against the documented values of the full file (its peak 0.01285753 at t = 8.97).

The tolerances are measured values with margin (docs/cases-3d.md gives the runs):
* taylor_green_3d at dx = 2 pi / 15 (3375 particles), diag_every = 1: the first-step dissipation is 1.085 times
  the exact 3 nu / 4 (error 0.085; 0.036 at dx = 2 pi / 20). Of the 0.085, about 0.14 is the start of the acoustic
  exchange (an inviscid run, Re = 1e9, shows 0.142 of the viscous rate in its first step) and -0.06 the viscous
  discretisation at 2.6 particles per kernel radius. Tolerance 0.15: a viscous term of the wrong size (a factor 2,
  or nu dropped: errors 1 and 0.86) fails it by far.
* dam_break_3d against dam_break at dx = 0.125, tank 3a, t = 0.3 (T = 1.33), both shifting (their default): the
  fronts differ by 0.0092 a, the column heights by 0.0097 a (0.0085 and 0.0041 a without shifting; 0.011 a at
  dx = 0.1): the 3-D kernel summed over the z layers is not the 2-D kernel, an O(h^2)
  quadrature difference. Tolerance 0.03 a (0.24 dx).
* hydrostatic_3d at dx = 0.1, t = 1 (gravity ramped over 0.5): pressure_l2 = 0.0068 (the 2-D case: 0.0078).
  Tolerance 0.02.
"""

import numpy as np
import pytest

import warp_sph
from warp_sph import InputError
from warp_sph_schemes.wcsph.cases3d import (TGV_DNS_PEAK, TGV_DNS_PEAK_TIME, TWO_PI, tgv3d_dissipation_errors,
                                            tgv3d_initial_dissipation, tgv3d_reference, tgv3d_velocity)

TG = dict(dx=TWO_PI / 15)


def test_exact_initial_enstrophy_matches_a_spectral_derivative():
    # the closed form 2 nu Omega(0), Omega = 3/8, against <|grad u|^2> of u0 differentiated by FFT on a 32^3 grid
    n = 32
    g = (np.arange(n) + 0.5) * TWO_PI / n
    X = np.stack([a.ravel() for a in np.meshgrid(g, g, g, indexing="ij")], axis=1)
    u = tgv3d_velocity(X).reshape(n, n, n, 3)
    k = np.fft.fftfreq(n, 1.0 / n)
    K = np.meshgrid(k, k, k, indexing="ij")
    grad2 = 0.0
    for c in range(3):
        uh = np.fft.fftn(u[..., c])
        for a in range(3):
            grad2 += np.mean(np.real(np.fft.ifftn(1j * K[a] * uh)) ** 2)
    assert grad2 == pytest.approx(0.75, rel=1e-12)
    assert tgv3d_initial_dissipation(1 / 1600) == pytest.approx(grad2 / 1600, rel=1e-12)
    assert 0.5 * np.mean(np.sum(u**2, axis=-1)) == pytest.approx(0.125, rel=1e-12)  # E(0) = 1/8


def test_the_stored_dns_reference_is_the_documented_table():
    ref = tgv3d_reference()
    t, K, eps, ens = ref.T
    assert ref.shape == (400, 4) and np.allclose(t, 0.05 * np.arange(400), atol=1e-12)
    assert K[0] == 0.125 and ens[0] == 0.375
    assert eps[0] == pytest.approx(tgv3d_initial_dissipation(1 / 1600), rel=1e-4)
    assert np.allclose(eps, 2 / 1600 * ens, rtol=5e-5)  # eps = 2 nu Omega (incompressible)
    # eps is -dK/dt: central differences of the 0.05 table agree to 1e-3 of the peak
    assert np.max(np.abs(-np.gradient(K, t)[1:-1] - eps[1:-1])) < 1e-3 * TGV_DNS_PEAK
    # the subsample reproduces the full file's peak (0.01285753 at t = 8.97) by a parabola through its largest row
    k = int(np.argmax(eps))
    y0, y1, y2 = eps[k - 1: k + 2]
    s = 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2)
    assert t[k] == pytest.approx(8.95) and eps[k] == pytest.approx(0.0128553, abs=1e-7)
    assert abs(t[k] + 0.05 * s - TGV_DNS_PEAK_TIME) < 0.005
    assert abs(y1 - 0.25 * (y0 - y2) * s - TGV_DNS_PEAK) < 1e-6


def _shifted(ref, s, a=0.0):
    """E(t) of the reference with eps scaled by (1 + a) and delayed by s (eps = eps(0) before s)."""
    t, K, eps = ref[:, 0], ref[:, 1], ref[:, 2]
    Ks = np.interp(t - s, t, K) - eps[0] * np.minimum(t - s, 0.0)
    return K[0] - (1 + a) * (K[0] - Ks)


def test_dissipation_errors_on_synthetic_histories():
    ref = tgv3d_reference()
    t, K, eps = ref[:, 0], ref[:, 1], ref[:, 2]
    # the reference itself: zero to the differentiation error (central differences over 0.05: 1.5e-4)
    e = tgv3d_dissipation_errors(t, K)
    assert e["dissipation_l2"] < 3e-4 and e["dissipation_l2_until"] == pytest.approx(10.0)
    assert e["dissipation_peak_error"] < 2e-4 and e["dissipation_peak_time_error"] <= 0.025 + 1e-12
    # eps 10 % too large everywhere: every relative error is 0.1
    e = tgv3d_dissipation_errors(t, _shifted(ref, 0.0, a=0.1))
    assert e["dissipation_l2"] == pytest.approx(0.1, abs=1e-3)
    assert e["dissipation_peak_error"] == pytest.approx(0.1, abs=1e-3)
    # eps half a time unit late: the peak time error is 0.5, the L2 that of the shifted curve on [0, 10]
    e = tgv3d_dissipation_errors(t, _shifted(ref, 0.5))
    assert e["dissipation_peak_time_error"] == pytest.approx(0.5, abs=0.03)
    assert e["dissipation_peak_error"] < 1e-3
    tf = np.linspace(0.0, 10.0, 20001)
    late = np.interp(tf - 0.5, t, eps, left=eps[0])
    now = np.interp(tf, t, eps)
    want = np.sqrt(np.sum((late - now) ** 2) / np.sum(now**2))  # uniform grid: the weights cancel
    assert e["dissipation_l2"] == pytest.approx(want, rel=0.01)
    # a series that stops at t = 5: L2 on [0, 5] only (reported), no peak errors; irregular sampling is fine
    ti = np.sort(np.concatenate([t[t <= 5.0], [0.013, 2.37]]))
    e = tgv3d_dissipation_errors(ti, np.interp(ti, t, K))
    assert e["dissipation_l2_until"] == pytest.approx(5.0) and e["dissipation_l2"] < 1e-3
    assert np.isnan(e["dissipation_peak_error"]) and np.isnan(e["dissipation_peak_time_error"])
    # a longer series is compared on [0, 10] only
    assert tgv3d_dissipation_errors(t, K)["dissipation_l2_until"] == pytest.approx(10.0)
    assert np.isnan(tgv3d_dissipation_errors(t[:1], K[:1])["dissipation_l2"])


def test_taylor_green_3d_initial_dissipation_is_viscous():
    r = warp_sph.simulate("taylor_green_3d", max_steps=4, diag_every=1, **TG)
    assert r.status == "ok"
    E0 = r.diagnostics["kinetic_energy"][0] / TWO_PI**3
    assert E0 == pytest.approx(0.125, rel=1e-4)
    assert r.errors["initial_dissipation_error"] < 0.15
    assert np.isnan(r.errors["dissipation_peak_error"]) and np.isnan(r.errors["dissipation_peak_time_error"])
    # the primary error exists on a short run, on the part run only (its domain is reported); over these 4 steps
    # (t = 0.03) it is 0.55: after the first step the exchange of kinetic and elastic energy (the weakly-compressible
    # start, absent from the incompressible DNS) dominates -dE/dt
    assert warp_sph.get_case("taylor_green_3d").primary_error == "dissipation_l2"
    assert r.measures["dissipation_l2_until"] == pytest.approx(r.time)
    assert 0.0 < r.errors["dissipation_l2"] < 1.0
    assert r.measures["kinetic_energy_end"] < E0


def test_taylor_green_3d_conserves_momentum_in_the_periodic_box():
    # jittered particles: the initial momentum is not zero, and no lattice symmetry keeps it
    # (measured drift over 20 steps: 4.5e-17 of sum m|u|; the bound leaves room for other thread counts)
    r = warp_sph.simulate("taylor_green_3d", max_steps=20, diag_every=5, jitter=0.2, seed=3, **TG)
    assert r.status == "ok"
    d = r.diagnostics
    scale = float(np.sum(r.fields["mass"] * np.linalg.norm(r.fields["velocity"], axis=1)))
    for k in ("momentum_x", "momentum_y", "momentum_z"):
        P = np.asarray(d[k])
        assert np.max(np.abs(P - P[0])) < 1e-12 * scale, k
    # and the jitter did move the particles off the lattice symmetry (else the test would prove less)
    assert abs(d["momentum_x"][0]) > 1e-8 * scale


def test_dam_break_3d_front_agrees_with_the_2d_case():
    kw = dict(dx=0.125, t_end=0.3, tank=3.0)
    r2 = warp_sph.simulate("dam_break", **kw)  # both shift by default (the free-surface band with it)
    r3 = warp_sph.simulate("dam_break_3d", w=0.75, **kw)
    assert r2.status == r3.status == "ok"
    assert r3.diagnostics["t"][-1] == pytest.approx(0.3)
    f2, f3 = r2.diagnostics["front_floor_x"][-1], r3.diagnostics["front_floor_x"][-1]
    assert f3 > 1.3  # the front has moved (from a = 1)
    assert abs(f3 - f2) < 0.03
    assert abs(r3.diagnostics["column_y"][-1] - r2.diagnostics["column_y"][-1]) < 0.03
    # the extruded flow stays 2-D: w is round-off (1.9e-10 of the O(1) speeds with the free-slip wall model)
    assert np.max(np.abs(r3.fields["velocity"][:, 2])) < 1e-9


def test_dam_break_3d_takes_the_2d_case_shifting():
    # the parameter reaches the set-up (shifting with the free-surface band, as the 2-D case's) and is on by
    # default, as the 2-D case's (without it the default pair leaks at dx 0.03); the set-up only, nothing compiled
    case = warp_sph.get_case("dam_break_3d")
    p = {k: v.default for k, v in case.all_params().items()}
    assert p["shifting"] is True and warp_sph.get_case("dam_break").params["shifting"].default is True
    off, on = case.setup({**p, "shifting": False}), case.setup(p)
    assert (off.shifting, off.free_surface) == (False, False) and (on.shifting, on.free_surface) == (True, True)


def test_hydrostatic_3d_pressure_after_a_short_run():
    r = warp_sph.simulate("hydrostatic_3d", dx=0.1, w=0.6, t_end=1.0, t_damp=0.5)
    assert r.status == "ok"
    assert r.errors["pressure_l2"] < 0.02
    assert r.errors["max_velocity"] < 0.05
    assert np.max(np.abs(r.fields["velocity"][:, 2])) < 1e-10


@pytest.mark.parametrize("case, kw, match", [
    ("taylor_green_3d", dict(dx=0.3), "does not divide"),
    ("taylor_green_3d", dict(dx=TWO_PI / 4), "too large"),
    ("hydrostatic_3d", dict(dx=0.1, w=0.3), "periodic width"),
    ("dam_break_3d", dict(dx=0.05, w=0.2), "periodic width"),
    ("dam_break_3d", dict(dx=2.0), "column width"),
])
def test_bad_input_is_one_clear_input_error(case, kw, match):
    with pytest.raises(InputError, match=match):
        warp_sph.simulate(case, max_steps=1, **kw)


# ------------------------------------------------------------------ pressure gauges and SPHERIC benchmark 2


@pytest.fixture
def hydrostatic_with_gauges():
    """A registered copy of hydrostatic_3d with two pressure gauges: mid-depth on the centre line, and one above
    the water (dry)."""
    import dataclasses

    base = warp_sph.get_case("hydrostatic_3d")

    def setup(p):
        out = base.setup(p)
        W = out.reference["w"]
        out.probes = {"mid": np.array([0.5 * float(p["Lx"]), 0.5 * float(p["H"]), 0.5 * W]),
                      "air": np.array([0.5 * float(p["Lx"]), 1.5 * float(p["H"]), 0.5 * W])}
        return out

    name = "test_hydrostatic_with_gauges"
    warp_sph.register_case(dataclasses.replace(base, name=name, setup=setup))
    yield name
    warp_sph.unregister_case(name)


def test_a_gauge_reads_the_hydrostatic_pressure(hydrostatic_with_gauges):
    # the same run as test_hydrostatic_3d_pressure_after_a_short_run (pressure_l2 0.0068): the mid-depth gauge is
    # the Shepard average of the fluid pressures (recomputed here from the final fields, to round-off), within 3 %
    # of rho0 g H / 2 (measured 1.7 % low at t = 1: the compressed column's surface sits lower and the ramp's
    # oscillation is not gone), zero before gravity acts, and the gauge above the water is dry (NaN)
    import reference as ref

    r = warp_sph.simulate(hydrostatic_with_gauges, dx=0.1, w=0.6, t_end=1.0, t_damp=0.5)
    p = r.diagnostics["pressure_mid"]
    f = r.fields
    point = np.array([1.0, 0.45, 0.3])
    rr = np.linalg.norm(f["x"] - point, axis=1)
    wv = ref.W("wendland_c2", 3, rr, f["smoothing_length"]) * f["mass"] / f["density"]
    assert r.status == "ok" and abs(p[0]) < 1e-12
    assert p[-1] == pytest.approx(np.sum(wv * f["pressure"]) / np.sum(wv), rel=1e-10)
    assert abs(p[-1] / (1.0 * 1.0 * 0.9 / 2) - 1) < 0.03
    assert np.all(np.isnan(r.diagnostics["pressure_air"]))


def test_spheric2_errors_of_the_measured_curves_themselves():
    from warp_sph_schemes.wcsph.spheric2 import probe_errors, kleefsman_data

    ref = kleefsman_data()
    t1, p1 = ref[1]
    assert len(t1) == 47 and len(ref[3][0]) == 49
    assert p1.max() == pytest.approx(2.022) and t1[np.argmax(p1)] == pytest.approx(1.711)
    e = probe_errors(t1, p1, t1, p1, "p1")
    assert e["p1_error"] == 0.0 and e["p1_peak_error"] == 0.0 and e["p1_impact_time_error"] == 0.0
    # the same curve 0.1 later in t*: the impact error is the delay; 20 % higher: the peak error 0.2, the curve
    # error 0.2 (every point 20 % off)
    e = probe_errors(t1 + 0.1, p1, t1, p1, "p1")
    assert e["p1_impact_time_error"] == pytest.approx(0.1, abs=1e-9) and e["p1_peak_error"] == 0.0
    assert 0.05 < e["p1_error"] < 1.0
    e = probe_errors(t1, 1.2 * p1, t1, p1, "p1")
    assert e["p1_peak_error"] == pytest.approx(0.2) and e["p1_error"] == pytest.approx(0.2)
    assert e["p1_error_late"] == pytest.approx(0.2)
    # a spike at the impact alone: the late error does not see it
    spike = p1 + np.where(np.abs(t1 - 1.711) < 0.01, 5.0, 0.0)
    e = probe_errors(t1, spike, t1, p1, "p1")
    assert e["p1_error"] > 0.05 and e["p1_error_late"] == 0.0
    # a dry gauge (the probe's NaN before the water arrives) reads 0, and the first wet sample, here a spike of
    # 10 at the impact, is not carried back to t* = 0: the error is the measured pre-impact values and the spike's
    before = (t1 < 1.6) & (p1 < 0.05)
    first_wet = int(np.argmax(~before))
    run = np.where(before, np.nan, p1)
    run[first_wet] = 10.0
    e = probe_errors(t1, run, t1, p1, "p1")
    expected = (np.sum(p1[before]) + 10.0 - p1[first_wet]) / len(t1) / np.mean(p1)
    assert before.sum() == 4 and e["p1_error"] == pytest.approx(expected, rel=1e-12)
    # a run that ends before the measured peak has no errors yet
    assert np.isnan(probe_errors(t1[:5], p1[:5], t1, p1, "p1")["p1_error"])


def test_the_excursion_tells_a_particle_pressed_against_a_wall_from_a_leak():
    # SPHERIC 2's runs at dx 0.0125 and 0.01 ended with one fluid centre 0.13 mm past the z+ side wall's face and
    # one 1.7 mm above the lid's (positions as recorded by docs/spheric2.py): both count as penetrated (outside the
    # tank), and their excursion, short of the walls' first row (dx / 2 = 5 mm at dx 0.01), says they were pressed
    # against the wall; a centre past that row on any face, through it
    from warp_sph_schemes.wcsph.cases_tank import outside_tank, tank_excursion

    size = (3.22, 1.0, 1.0)
    pressed = np.array([[0.53617, 0.28955, 1.00013], [3.09044, 1.00174, 0.26078], [1.0, 0.5, 0.5]])
    assert outside_tank(pressed, size).tolist() == [True, True, False]
    assert tank_excursion(pressed, size) == pytest.approx(0.00174, abs=1e-12)
    for through in ([1.0, -0.0051, 0.5], [3.2251, 0.5, 0.5], [1.0, 0.5, -0.0051], [1.0, 1.0051, 0.5]):
        assert tank_excursion(np.array([through, [1.0, 0.5, 0.5]]), size) == pytest.approx(0.0051)
    assert tank_excursion(np.array([[0.5, 0.5, 0.5]]), size) == 0.0


def test_spheric2_sets_up_and_refuses_what_does_not_fit():
    # a few steps at dx = 1/16: the tank, the obstacle and the column built, the gauges dry (the water has not
    # reached the obstacle at t = 0.02 s), no fluid outside the tank
    r = warp_sph.simulate("dam_break_obstacle_3d", dx=1 / 16, t_end=0.02)
    assert r.status == "ok" and r.measures["penetrated"] == 0 and r.measures["excursion"] == 0.0
    assert np.all(np.isnan(r.diagnostics["pressure_P1"]))
    # the profile gauges upstream of P1 and P3 along the face's normal are recorded too (dry as well)
    from warp_sph_schemes.wcsph.spheric2 import spheric2_gauges
    gauges = spheric2_gauges()
    assert len(gauges) == 10 and gauges["P1-40mm"] == pytest.approx((2.38, 0.021, 0.5))
    assert all(np.all(np.isnan(r.diagnostics[f"pressure_{k}"])) for k in gauges)
    # column 20 x 9 x 16; walls, 3 layers: x- and x+ 3 x 19 x 22 each, floor 52 x 3 x 22, z- and z+ 52 x 16 x 3
    # each, the lid 58 x 3 x 22, the obstacle 3 x 3 x 6
    tank = 2 * 3 * 19 * 22 + 52 * 3 * 22 + 2 * 52 * 16 * 3 + 58 * 3 * 22
    assert len(r.fields["x"]) == 20 * 9 * 16 and r.summary["wall_particles"] == tank + 3 * 3 * 6
    with pytest.raises(InputError, match="must divide the tank's 1 m width"):
        warp_sph.simulate("dam_break_obstacle_3d", dx=0.03)
    with pytest.raises(InputError, match="obstacle's height"):
        warp_sph.simulate("dam_break_obstacle_3d", dx=0.125)
