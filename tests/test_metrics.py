"""The wcsph cases' errors measure what they say (issue 11: metrics that do not flatter)."""

import numpy as np
import pytest

import warp_sph
from warp_sph_schemes.wcsph.cases_tank import compressible_column


def test_the_compressible_column_holds_its_mass_and_weight():
    """p(0) = 0 at the surface, p(H') = rho0 g H at the bottom (the weight), and the Tait density integrates to
    the mass of the uncompressed column; at c0 = 10 sqrt(g H) the column is 0.49 % shorter."""
    H, g, c0, gamma = 0.9, 1.0, 10 * np.sqrt(0.9), 7.0
    Hc, p_of = compressible_column(H, g, c0, gamma)
    B = c0**2 / gamma
    z = np.linspace(0.0, Hc, 20001)
    rho = (1.0 + p_of(z) / B) ** (1.0 / gamma)
    mass = np.sum(0.5 * (rho[1:] + rho[:-1]) * np.diff(z))
    assert p_of(0.0) == 0.0
    assert p_of(Hc) == pytest.approx(g * H, rel=1e-12)
    assert mass == pytest.approx(H, rel=1e-8)
    assert 1 - Hc / H == pytest.approx(0.0049, abs=2e-4)
    # dp/dz = g rho(p)
    dpdz = np.gradient(p_of(z), z)
    np.testing.assert_allclose(dpdz[1:-1], g * rho[1:-1], rtol=1e-6)


def test_taylor_green_reports_vector_errors_and_the_energy_decay():
    r = warp_sph.simulate("taylor_green", dx=1 / 16, t_end=0.1)
    e = r.errors
    # | |u| - |u_e| | <= |u - u_e| per particle: the speed-only (PySPH) number can only flatter
    assert e["velocity_l1_vector"] >= e["velocity_l1"] > 0
    assert e["velocity_linf"] >= e["velocity_l1_vector"] * 0.5
    assert np.isfinite(e["kinetic_energy_error"]) and np.isfinite(e["ke_decay_rate_error"])
    assert r.measures["ke_decay_rate"] < 0  # the vortex loses energy
    assert warp_sph.get_case("taylor_green").primary_error == "velocity_l1_vector"


def test_hydrostatic_error_against_the_compressed_column():
    """The nominal reference rho0 g (H - y) ignores that the Tait column is compressed by its weight; with a
    pressure gradient exact for linear fields (the renormalised pair) the compression is the bias left, and
    against the compressed column the error is smaller for the same run (0.67 % against 0.77 % at dx = 0.1,
    t = 3; 0.30 % against 0.37 % at dx = 0.05)."""
    r = warp_sph.simulate("hydrostatic", dx=0.1, t_end=1.5,
                          operators={"divergence": "renormalised", "pressure_gradient": "renormalised_conservative"})
    assert r.status == "ok"
    assert r.errors["pressure_l2"] < r.errors["pressure_l2_nominal"]
    assert r.measures["column_height_exact"] < 0.9


def test_dam_break_front_is_the_fluid_edge_on_the_floor():
    """front_edge: the largest centre x among the particles on the floor + dx/2; the run reports the front and
    the residual column height at T = 1 (and NaN at the T it does not reach)."""
    dx = 0.1
    r = warp_sph.simulate("dam_break", dx=dx, t_end=1.2 / np.sqrt(2 * 9.81))
    assert r.status == "ok"
    m = r.measures
    assert m["front_T1"] > 1.0 + 0.5 * dx  # the front has left the column's foot
    assert 1.0 < m["height_T1"] < 2.0 + 0.5 * dx  # the column has dropped
    assert np.isnan(m["front_T2"]) and np.isnan(m["height_T3"])
    d = r.diagnostics
    assert np.all(d["front_floor_x"] <= d["front_x"])
    assert np.isfinite(r.errors["front_edge_error"]) and np.isfinite(r.errors["front_edge_error_ko"])
    assert np.all(d["column_connected_y"] <= d["column_y"] + 0.5 * dx + 1e-12)
    assert 1.0 < m["column_T1"] <= m["height_T1"] + 1e-12 and np.isnan(m["column_T3"])


def test_the_connected_column_ignores_a_detached_drop():
    # one particle of the wall column lifted 1 a above the column's top: the highest centre (column_y) follows it,
    # the floor-connected top does not (it stops below the gap); lifted by 0.9 dx only (1.9 dx above the next
    # particle down: less than the two-spacing gap), the column reaches it
    dx = 0.1
    s = warp_sph.build_solver("dam_break", dx=dx)
    before = s.record()
    x = s.x.numpy()
    strip = np.flatnonzero(x[: s.nf, 0] < s.diag_col)
    top = strip[np.argmax(x[strip, 1])]
    y0 = x[top, 1]
    assert abs(before["column_connected_y"] - (y0 + 0.5 * dx)) <= 0.5 * dx + 1e-12
    x[top, 1] = y0 + 1.0
    s.x.assign(x)
    lifted = s.record()
    assert lifted["column_y"] == y0 + 1.0
    assert lifted["column_connected_y"] < y0 + 0.5 * dx + 1e-12
    x[top, 1] = y0 + 0.9 * dx
    s.x.assign(x)
    assert s.record()["column_connected_y"] >= y0 + 0.9 * dx


@pytest.mark.parametrize("dx, centre_count", [(0.1, 1.0), (0.03, 0.09 / 0.099)])
def test_the_wall_depth_is_the_strip_volume_over_its_width(dx, centre_count):
    """wall_depth: the fluid volume in the first tenth of the column's width, each particle's cell counted by its
    fraction inside the strip, over the strip's width. At the start it is the column's height (its top centre +
    dx/2), also where the strip is not a whole number of spacings (dx = 0.03: 0.099 a, 3.3 columns; counting
    centres would give 3 columns: 9 % less); after particles move it is the same sum computed here from the fields."""
    s = warp_sph.build_solver("dam_break", dx=dx)
    x = s.x.numpy()[: s.nf]
    V = s.m.numpy()[: s.nf] / (s.setup.rho0 + s.rho.numpy()[: s.nf])
    width = x[:, 0].max() - x[:, 0].min() + dx
    assert s.strip_x == pytest.approx(0.1 * width, rel=1e-12) and s.strip_area == pytest.approx(0.1 * width)

    def strip_depth(x):
        return np.sum(V * np.clip((s.strip_x - x[:, 0]) / dx + 0.5, 0.0, 1.0)) / s.strip_area

    start = s.record()["wall_depth"]
    assert start == pytest.approx(x[:, 1].max() + 0.5 * dx, rel=1e-12)
    assert np.sum(V * (x[:, 0] < s.strip_x)) / s.strip_area == pytest.approx(centre_count * start, rel=1e-12)
    rng = np.random.default_rng(3)
    moved = x + rng.uniform(-0.4 * dx, 0.4 * dx, x.shape)
    s.x.assign(np.concatenate([moved, s.x.numpy()[s.nf:]]))
    depth = s.record()["wall_depth"]
    assert depth == pytest.approx(strip_depth(moved), rel=1e-12)
    assert depth != pytest.approx(start, rel=1e-6)  # the moved particles changed it


def test_viscous_dam_break_against_its_converged_reference():
    """dam_break_viscous (Re = 313, alpha = 0, free-slip walls): its errors are the misfits of front_T / depth_T
    against the reference, and at dx = a/20 they are within 3 % (measured 2.0 % and 1.35 %, classic pair; the
    series a/25, a/50, a/100 falls to 0.2 %, docs/validation.md §2.3); the physical constants that define the
    reference are not parameters."""
    from warp_sph_schemes.wcsph.cases_tank import DB_VISCOUS_REFERENCE

    r = warp_sph.simulate("dam_break_viscous", dx=0.05, neighbour_skin=0.15,
                          operators={"divergence": "classic", "pressure_gradient": "conservative"})
    assert r.status == "ok" and r.measures["T_end"] > 3.0 and r.measures["penetrated"] == 0
    for q in ("front", "depth"):
        got = np.array([r.measures[f"{q}_T{k}"] for k in (1, 2, 3)])
        assert r.errors[f"{q}_ref_error"] == pytest.approx(np.max(np.abs(got / DB_VISCOUS_REFERENCE[q] - 1)))
    assert r.errors["front_ref_error"] < 0.03 and r.errors["depth_ref_error"] < 0.03
    assert "artificial_viscosity" not in r.summary["terms"] and "laminar_viscosity" in r.summary["terms"]
    with pytest.raises(warp_sph.InputError, match="unknown parameter of case 'dam_break_viscous' 'nu'"):
        warp_sph.simulate("dam_break_viscous", dx=0.05, nu=0.02)
