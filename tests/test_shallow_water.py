"""The well-balanced SPH shallow-water scheme: exact lake at rest, exact mass conservation, convergence
to the Stoker solution, positivity on dry beds, the shock position of the Goutal bump, refusals and
failure reports. Tolerances are stated next to the resolution that justifies them."""

import json

import numpy as np
import pytest

import warp_sph
from warp_sph import InputError, cli
from warp_sph import CaseSpec

ADMISSIBLE = ["conservative", "renormalised_conservative", "lacome", "lacome_consistent"]


@pytest.mark.parametrize("flux", ADMISSIBLE)
@pytest.mark.parametrize("H0", [2.0, 0.15])
@pytest.mark.parametrize("order", [1, 2])
def test_lake_at_rest_is_exact(flux, H0, order):
    # 10^4 steps, 30 % position jitter, Voronoi weights, smoothing lengths varying by +-20 %, float64;
    # H0 = 2 immersed (H/X form), H0 = 0.15 emerged (hydrostatic reconstruction, wet/dry). Order 2 over the
    # emerged bump: the pairs with a dry side stay first order (before: max|u| 0.15 m/s on this set)
    r = warp_sph.simulate("lake_at_rest", operators={"flux": flux}, H0=H0, dx=0.25, jitter=0.3, h_variation=0.2,
                          max_steps=10_000, t_end=1e9, diag_every=500, order=order)
    assert r.status == "ok" and r.steps == 10_000
    assert r.summary["form"] == ("wb_x" if H0 > 1 else "hydrostatic")
    assert r.errors["max_velocity"] <= 1e-12
    assert r.errors["max_surface_deviation"] <= 1e-12
    if H0 < 1:
        assert r.fields["depth"].min() == 0.0  # the bump really emerges


def test_lake_at_rest_second_order_and_hll():
    for extra in ({"order": 2}, {"flux_function": "hll", "H0": 0.15}):
        r = warp_sph.simulate("lake_at_rest", dx=0.25, jitter=0.3, h_variation=0.2, max_steps=1000, t_end=1e9,
                              diag_every=250, **extra)
        assert r.status == "ok"
        assert r.errors["max_velocity"] <= 1e-12 and r.errors["max_surface_deviation"] <= 1e-12, extra


@pytest.mark.parametrize("case,extra", [
    ("stoker", {}), ("stoker", {"bed": 0.5, "jitter": 0.3, "h_variation": 0.2}),
    ("stoker", {"lagrangian": True, "dx": 0.1, "order": 1}),
    ("stoker", {"order": 2, "flux": "lacome", "h_variation": 0.2}),
    ("ritter", {}), ("ritter", {"flux_function": "hll"}),
    ("lake_at_rest", {"H0": 0.15, "t_end": 2.0}),
])
def test_mass_is_conserved_to_round_off(case, extra):
    extra = dict(extra)
    ops = {"flux": extra.pop("flux")} if "flux" in extra else None
    r = warp_sph.simulate(case, operators=ops, **extra)
    assert r.status == "ok"
    mass = r.diagnostics["mass"]
    assert np.max(np.abs(mass - mass[0])) <= 1e-13 * mass[0]


def test_stoker_converges_under_refinement():
    # first-order Rusanov at a shock on regular particles: L1(h) ~ dx^0.7 (docs/theory.md §4.3 check);
    # measured here: dx 0.06 -> 1.08e-2, 0.03 -> 6.6e-3, 0.015 -> 4.2e-3
    dxs = [0.06, 0.03, 0.015]
    errs = [warp_sph.simulate("stoker", dx=dx).errors["h_l1"] for dx in dxs]
    orders = np.diff(np.log(errs)) / np.diff(np.log(dxs))
    assert np.all(orders >= 0.6), (errs, orders)
    assert errs[-1] < 5e-3


def test_second_order_is_more_accurate():
    e1 = warp_sph.simulate("stoker", dx=0.03, order=1).errors["h_l1"]
    e2 = warp_sph.simulate("stoker", dx=0.03, order=2).errors["h_l1"]
    assert e2 < 0.5 * e1


@pytest.mark.parametrize("extra", [{}, {"flux_function": "hll"}, {"order": 2}])
def test_ritter_depth_stays_non_negative(extra):
    r = warp_sph.simulate("ritter", **extra)
    assert r.status == "ok" and r.summary["form"] == "hydrostatic"
    assert np.all(np.isfinite(r.fields["depth"])) and np.all(np.isfinite(r.fields["velocity"]))
    assert r.fields["depth"].min() >= 0.0 and r.diagnostics["min_depth"].min() >= 0.0
    # SPH fronts lag the exact 2 sqrt(g h_l) t; at dx = 0.05 the lag stays under 30 %
    assert 0.0 < r.errors["front_error"] < 0.3


def test_ritter_front_at_order_2():
    # issue 20: the wet/dry front at order 2 is set by the MUSCL limiter and by what it reconstructs. dx = 0.025
    # (640 particles), limiter=auto (superbee: the initial state has dry particles): the 1e-3 m crossing is 2.3 %
    # behind its exact position on the lattice and 2.2 % on 30 % jittered variable-h particles with
    # lacome_consistent (mc: 6.7 % and 7.4 %; minmod, the first default: 7.7 % and 9.4 %). The MC limiter on
    # (H, q) instead ejects a film of ~1e-4 m at u > 6.6 m/s that reaches the far wall (front "at" 9.99 m): with
    # (H, u) (reconstruct=auto in the hydrostatic form) nothing runs ahead of the exact front
    for flux, extra, bound in (("renormalised_conservative", {}, 0.03),
                               ("lacome_consistent", {"jitter": 0.3, "h_variation": 0.3}, 0.03)):
        r = warp_sph.simulate("ritter", operators={"flux": flux}, dx=0.025, order=2, **extra)
        assert r.status == "ok" and r.summary["muscl"] == "superbee limiter on (H, u)", flux
        assert 0.0 < r.errors["front_error"] < bound, (flux, r.errors)
        assert r.measures["front_position"] < r.measures["front_exact"], flux  # behind, not ahead, at this dx
        x, h = r.fields["x"], r.fields["depth"]
        assert h[x > 2 * np.sqrt(9.81) * r.time + 0.1].max(initial=0.0) < 1e-6, flux  # no precursor film
        assert h.min() >= 0.0


def test_hll_dry_speeds_keep_the_flux_antisymmetric():
    # HLL against a dry side uses the dry-bed front speed u + 2 c (Toro 2001) only where exactly one side is dry:
    # with both sides dry the estimates would differ between (i, j) and (j, i) and mass would not be conserved
    r = warp_sph.simulate("ritter", dx=0.05, order=2, flux_function="hll")
    assert r.status == "ok"
    mass = r.diagnostics["mass"]
    assert np.max(np.abs(mass - mass[0])) <= 1e-13 * mass[0]


def test_emerged_bump_stays_non_negative():
    r = warp_sph.simulate("lake_at_rest", H0=0.15, jitter=0.2, t_end=5.0)
    assert r.status == "ok" and r.fields["depth"].min() >= 0.0 and np.all(np.isfinite(r.fields["depth"]))


def test_bump_shock_position():
    # second order (MUSCL + minmod, SSP-RK2), dx = 0.1 m, t = 400 s (steady: mass rate 4e-7 of q): the jump at
    # 11.6412 m, 24 mm before 11.6656 m, converging from below (7.8 mm at dx 0.05, 1.9 mm at 0.025). With the
    # pressure term g/2 X_ij (H_ij^2 - H_i^2) it sat at 11.659, 11.674, 11.679: the nonconservative product
    # g h dH integrated by a quadrature that is not exact across the jump, an error that refinement does not remove
    r = warp_sph.simulate("bump_shock", order=2, dx=0.1)
    assert r.status == "ok" and r.measures["mass_rate"] < 1e-6
    assert abs(r.measures["shock_reference"] - 11.6656) < 1e-3
    assert -0.035 < r.measures["shock_position"] - r.measures["shock_reference"] < -0.015
    assert r.errors["h_l1"] < 1.5e-3 and r.errors["discharge_l1_smooth"] < 1e-3


def test_bump_subcritical_matches_bernoulli():
    # first order, dx = 0.1 m, t = 300 s (steady: mass rate 3e-10 of q): mean |h - h_Bernoulli| = 2.1e-3 m (1e-3
    # of the depth), discharge 0.07 %; second order 1.2e-4 m and 0.004 %
    r = warp_sph.simulate("bump_subcritical", dx=0.1, order=1)
    assert r.status == "ok" and r.errors["h_l1"] < 4e-3 and r.errors["discharge_l1"] < 1e-3
    assert r.measures["mass_rate"] < 1e-6
    r = warp_sph.simulate("bump_subcritical", dx=0.1, order=2)
    assert r.errors["h_l1"] < 3e-4 and r.errors["discharge_l1"] < 1e-4


def test_refusals():
    with pytest.raises(InputError, match="'classic' cannot serve as the flux operator.*use its adjoint 'conservative'"):
        warp_sph.simulate("stoker", operators={"flux": "classic"})
    with pytest.raises(InputError, match="'renormalised' cannot serve.*'renormalised_conservative'"):
        warp_sph.simulate("stoker", operators="renormalised")
    with pytest.raises(InputError, match="HLL flux-difference term"):
        warp_sph.simulate("stoker", flux_function="hll", form="wb_x")
    with pytest.raises(InputError, match="over a varying bed"):
        warp_sph.simulate("lake_at_rest", lagrangian=True)
    with pytest.raises(InputError, match="unknown parameter of case 'stoker' 'x_0'.*Did you mean 'x0'"):
        warp_sph.simulate("stoker", x_0=1.0)
    with pytest.raises(InputError, match="unknown case 'stokr'.*Did you mean 'stoker'"):
        warp_sph.simulate("stokr")
    with pytest.raises(InputError, match="unknown operator slot"):
        warp_sph.simulate("stoker", operators={"pressure_gradient": "conservative"})
    with pytest.raises(InputError, match="leaves 2 particles"):
        warp_sph.simulate("stoker", dx=5.0)


def test_blow_up_is_reported_not_raised():
    r = warp_sph.simulate("stoker", cfl=20.0)
    assert r.status == "failed"
    f = r.failure
    assert f["step"] >= 1 and f["time"] > 0 and f["field"] == "depth" and 0 <= f["particle"] < r.particles
    assert f["reason"] in ("negative depth", "non-finite")
    # what was computed before the failure is kept: the initial diagnostics and the last good state
    assert len(r.diagnostics["t"]) >= 1 and np.all(np.isfinite(r.fields["depth"]))
    assert cli.main(["run", "stoker", "--set", "cfl=20"]) == 1


def _periodic_setup(p):
    from warp_sph_schemes.shallow_water import ShallowWaterSetup, particle_line

    x, w, ell = particle_line(0.0, 10.0, float(p["dx"]), float(p["jitter"]), 1.3, float(p["h_variation"]), 0)
    h = 1.0 + 0.1 * np.exp(-((x - 5.0) ** 2))
    return ShallowWaterSetup(x, w, ell, np.zeros_like(x), h, 0.2 * h, (0.0, 10.0), periodic=True)


def test_periodic_outside_case_conserves_mass_and_momentum():
    # mass: exact on any particles. Momentum: the H/X source g/2 H_i^2 sum_j 2 X_ij dW_ij reduces to
    # g/2 H_i^2 2 M0_i on a flat bed, zero only where M0 = 0: on the regular periodic set, or where the rows are
    # solved (docs/theory.md §4.3, "Conservation"); on the jittered set with the plain pair it must not be claimed.
    case = CaseSpec(name="test_periodic_hump", scheme="shallow_water", summary="test", params={
        "dx": (0.05, ""), "t_end": (1.0, "")}, setup=_periodic_setup, errors=lambda r, p: {})

    warp_sph.register_case(case)
    try:
        # the default flux (consistent_linear) solves its rows to zero: M0 = 0 on the jittered set too
        for jitter, flux, momentum_exact in ((0.0, None, True), (0.2, None, True),
                                             (0.2, "renormalised_conservative", False)):
            r = warp_sph.simulate("test_periodic_hump", jitter=jitter, h_variation=0.2 * jitter,
                                  operators={"flux": flux} if flux else None)
            assert r.status == "ok" and r.summary["ghost_particles"] == 0
            m, p = r.diagnostics["mass"], r.diagnostics["momentum"]
            assert np.max(np.abs(m - m[0])) <= 1e-13 * m[0]
            drift = np.max(np.abs(p - p[0]))
            assert (drift <= 1e-12 * m[0]) if momentum_exact else (drift > 1e-6 * m[0])
    finally:
        warp_sph.unregister_case("test_periodic_hump")


def test_cli_run_json(capsys):
    assert cli.main(["run", "stoker", "--dx", "0.06", "--flux", "lacome", "--set", "h_variation=0.1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("case", "scheme", "operators", "status", "steps", "wall_time_s", "particles", "errors"):
        assert key in out
    assert out["operators"]["flux"] == "lacome" and out["status"] == "ok" and set(out["errors"]) == {
        "h_l1", "u_l1", "h_l1_disturbed", "u_l1_disturbed", "middle_depth_error", "middle_velocity_error"}
    assert out["summary"]["terms"] == ["correction matrix", "grad h", "MUSCL reconstruction"]  # order 2


def test_bathymetry_from_samples_keeps_the_lake_at_rest():
    from warp_sph_schemes.shallow_water import ShallowWaterSetup, as_bathymetry, particle_line

    xs = np.linspace(0.0, 10.0, 11)
    zs = np.array([0, 0, 0.1, 0.3, 0.2, 0.25, 0.1, 0, 0, 0.05, 0])
    bed = as_bathymetry((xs, zs))
    np.testing.assert_allclose(bed(np.array([2.5, 4.0])), [0.2, 0.2])

    def setup(p):
        x, w, ell = particle_line(0.0, 10.0, 0.1, 0.3, 1.3, 0.2, 3)
        return ShallowWaterSetup(x, w, ell, None, np.maximum(1.0 - bed(x), 0), np.zeros_like(x), (0, 10.0),
                                 bathymetry=(xs, zs), H0=1.0)


    warp_sph.register_case(CaseSpec(name="test_sampled_bed", scheme="shallow_water", summary="test",
                                    params={"dx": (0.1, ""), "t_end": (2.0, "")}, setup=setup,
                                    errors=lambda r, p: {}))
    try:
        r = warp_sph.simulate("test_sampled_bed")
        assert r.status == "ok"
        assert np.nanmax(r.diagnostics["max_velocity"]) <= 1e-12
        assert np.nanmax(r.diagnostics["max_surface_deviation"]) <= 1e-12
    finally:
        warp_sph.unregister_case("test_sampled_bed")
    with pytest.raises(InputError, match="strictly increasing"):
        as_bathymetry(([0, 0], [1, 1]))


def test_pair_limiters_are_their_textbook_forms():
    # the pair form of each MUSCL limiter (fluxes._limiters) against its textbook formula in the upwind difference
    # D_up = 2 c - D and the pair difference D, on a grid of (c, D) with both signs; and the TVD bound every one of
    # them keeps: the increment has D's sign (or is zero) and at most 2 |D|, so the interface U_i + delta / 2
    # stays between U_i and U_j
    import warp as wp
    from conftest import DEVICE
    from warp_sph_schemes.shallow_water.fluxes import LIMITERS, _limiters

    v = np.array([-3.0, -1.0, -0.25, 0.0, 0.4, 1.0, 2.5])
    c, D = (a.ravel() for a in np.meshgrid(v, v, indexing="ij"))
    Du = 2 * c - D

    def mm(a, b):
        return np.where(a * b > 0, np.sign(a) * np.minimum(np.abs(a), np.abs(b)), 0.0)

    same = Du * D > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        want = {"minmod": mm(c, D), "mc": mm(c, mm(2 * D, 2 * Du)),
                "van_leer": np.where(same, 2 * Du * D / (Du + D), 0.0),
                "van_albada": np.where(same, Du * D * (Du + D) / (Du * Du + D * D), 0.0),
                # Roe's phi(r) = max(0, min(2 r, 1), min(r, 2)), r = D_up / D, delta = phi(r) D
                "superbee": np.where(D != 0, np.maximum(0.0, np.maximum(np.minimum(2 * Du / D, 1.0),
                                                                        np.minimum(Du / D, 2.0))) * D, 0.0)}
    assert set(want) == set(LIMITERS)
    f = _limiters("float64")
    names = ("minmod", "mc", "van_leer", "van_albada", "superbee")
    assert set(names) == set(f)
    lim0, lim1, lim2, lim3, lim4 = (f[k] for k in names)

    @wp.kernel(enable_backward=False, module="unique")
    def apply(c: wp.array(dtype=wp.float64), D: wp.array(dtype=wp.float64), out: wp.array2d(dtype=wp.float64)):
        i = wp.tid()  # one kernel for all of them: one compile
        out[i, 0] = lim0(c[i], D[i])
        out[i, 1] = lim1(c[i], D[i])
        out[i, 2] = lim2(c[i], D[i])
        out[i, 3] = lim3(c[i], D[i])
        out[i, 4] = lim4(c[i], D[i])

    out = wp.zeros((len(c), len(names)), dtype=wp.float64, device=DEVICE)
    wp.launch(apply, dim=len(c), inputs=[wp.array(c, dtype=wp.float64, device=DEVICE),
                                         wp.array(D, dtype=wp.float64, device=DEVICE), out], device=DEVICE)
    got = out.numpy()
    for k, name in enumerate(names):
        np.testing.assert_allclose(got[:, k], want[name], rtol=1e-15, atol=0.0, err_msg=name)
        assert np.all(got[:, k] * D >= 0) and np.all(np.abs(got[:, k]) <= 2 * np.abs(D) * (1 + 1e-15)), name
