"""Units on every stored field (dimension always, SI unit where the case is in SI) and the H5MD export: the
layout H5MD 1.1 prescribes, read back by :func:`warp_sph.read_h5md` equal to the run file's snapshots."""

import h5py
import numpy as np
import pytest

import warp_sph
from warp_sph import InputError, cli
from warp_sph.io import units


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """One small run per scheme with output: wcsph with walls (SI), sph_ale (its volume), shallow water (1-D,
    SI) and a nondimensional case."""
    d = tmp_path_factory.mktemp("units")
    spec = {"dam_break": ("dam_break", dict(dx=0.1, t_end=0.04, output_interval=0.02, output_format="h5md")),
            "dam_break_ale": ("dam_break", dict(scheme="sph_ale", dx=0.1, t_end=0.02)),
            "stoker": ("stoker", dict(dx=0.1, t_end=0.2, output_interval=0.1)),
            "taylor_green": ("taylor_green", dict(dx=0.1, t_end=0.02, output_interval=0.01))}
    out = {}
    for name, (case, kw) in spec.items():
        path = str(d / f"{name}.h5")
        warp_sph.simulate(case, output=path, **kw)
        out[name] = path
    return out


def _datasets(f):
    for gname in ("final", "walls", "diagnostics", *(f"snapshots/{k}" for k in f.get("snapshots", {}))):
        if gname in f:
            for k, d in f[gname].items():
                if k != "vertices":
                    yield f"{gname}/{k}", d


@pytest.mark.parametrize("name", ["dam_break", "dam_break_ale", "stoker"])
def test_every_field_of_an_si_case_has_its_dimension_and_unit(runs, name):
    with h5py.File(runs[name]) as f:
        assert f.attrs["unit_system"] == "SI"
        missing = [p for p, d in _datasets(f) if "dimension" not in d.attrs or "unit" not in d.attrs]
        assert not missing
        for p, d in _datasets(f):
            assert d.attrs["unit"] == units.si_unit(d.attrs["dimension"]), p
        if "walls" in f:
            assert f["walls/pressure"].attrs["unit"] == "kg m-1 s-2"
        assert f["final/velocity"].attrs["unit"] == "m s-1"


def test_a_nondimensional_case_states_its_scales_and_no_si_unit(runs):
    with h5py.File(runs["taylor_green"]) as f:
        assert f.attrs["unit_system"] == "nondimensional"
        assert "velocities in the peak speed U" in f.attrs["reference_scales"]
        assert all("dimension" in d.attrs and "unit" not in d.attrs for _, d in _datasets(f))
    back = warp_sph.read_result(runs["taylor_green"])
    assert back.units["system"] == "nondimensional" and back.units["dimensions"]["pressure"] == "M L-1 T-2"


def test_the_dimension_tables_are_consistent():
    """Identities between the declared dimensions: p ~ rho u^2, mass = density x volume (per unit depth in 2-D),
    kinetic energy = mass u^2, momentum = mass u; shallow water: discharge = depth u, its "mass" = weight x
    depth."""
    tank = warp_sph.get_scheme("wcsph")  # noqa: F841 - the registry is loaded
    from warp_sph_schemes.shallow_water.setup import DIMENSIONS as SW
    from warp_sph_schemes.tank.physics import tank_dimensions

    for dim in (2, 3):
        t = tank_dimensions(dim)
        assert units.times(t["density"], t["velocity"], t["velocity"]) == units.times(t["pressure"])
        assert units.times(t["density"], t["volume"]) == units.times(t["mass"])
        assert units.times(t["mass"], t["velocity"], t["velocity"]) == units.times(t["kinetic_energy"])
        assert units.times(t["mass"], t["velocity"]) == units.times(t["momentum_*"])
    assert units.times(SW["depth"], SW["velocity"]) == units.times(SW["discharge"])
    assert units.times(SW["weight"], SW["depth"]) == units.times(SW["mass"])
    assert units.times(SW["weight"], SW["discharge"]) == units.times(SW["momentum"])


def test_unit_strings_follow_h5md_syntax():
    assert units.si_unit("M L-1 T-2") == "kg m-1 s-2"
    assert units.si_unit("L2 T-1") == "m+2 s-1"
    assert units.si_unit("1") == "1"
    assert units.dimension_string({"L": 3, "T": -1}) == "L+3 T-1"
    with pytest.raises(ValueError, match="'K' is not L, M or T"):
        units.si_unit("K")
    with pytest.raises(ValueError, match="each once"):
        units.si_unit("L L")


def test_every_registered_case_states_its_unit_system():
    unstated = [c for c in warp_sph.case_names() if not warp_sph.get_case(c).units]
    assert not unstated


def test_the_h5md_file_has_the_layout_h5md_prescribes(runs):
    h5md = runs["dam_break"][:-3] + ".h5md"  # --format h5md wrote it beside the run file
    back = warp_sph.read_result(runs["dam_break"])
    with h5py.File(h5md) as f:
        assert list(f["h5md"].attrs["version"]) == [1, 1]
        assert f["h5md/author"].attrs["name"] and f["h5md/creator"].attrs["name"] == "warp-sph"
        assert f["h5md/modules/units"].attrs["system"] == "SI"
        g = f["particles/fluid"]
        assert int(g["box"].attrs["dimension"]) == 2 and len(g["box"].attrs["boundary"]) == 2
        n, N = len(back.snapshots), back.particles
        assert g["position/value"].shape == (n, N, 2) and g["position/value"].attrs["unit"] == "m"
        np.testing.assert_array_equal(g["position/step"][()], [s[1] for s in back.snapshots])
        np.testing.assert_array_equal(g["position/time"][()], [s[0] for s in back.snapshots])
        assert g["position/step"].dtype.kind == "i" and g["pressure/value"].attrs["unit"] == "kg m-1 s-2"
        walls = f["particles/walls/position"]
        assert walls.shape == back.walls["x"].shape
        obs = f["observables/mass"]
        assert obs["step"].dtype.kind == "i" and obs["step"].shape == obs["value"].shape == obs["time"].shape
        assert obs["step"][-1] == back.steps
    t = warp_sph.read_h5md(h5md)
    for k, (_, _, fields) in enumerate(back.snapshots):
        np.testing.assert_array_equal(t["position"][k], fields["x"])
        np.testing.assert_array_equal(t["density"][k], fields["density"])
    assert t["units"]["velocity"] == "m s-1"


def test_h5md_of_a_1d_and_a_periodic_run(runs, tmp_path):
    t = warp_sph.read_h5md(warp_sph.write_h5md(runs["stoker"], str(tmp_path / "s.h5md")))
    back = warp_sph.read_result(runs["stoker"])
    assert t["position"].shape == (len(back.snapshots), back.particles, 1)
    np.testing.assert_array_equal(t["position"][-1, :, 0], back.snapshots[-1][2]["x"])
    assert t["box"]["boundary"] == ["none"]
    tg = warp_sph.read_h5md(warp_sph.write_h5md(runs["taylor_green"], str(tmp_path / "tg.h5md")))
    assert tg["box"]["boundary"] == ["periodic", "periodic"]
    np.testing.assert_allclose(tg["box"]["edges"], [1.0, 1.0])
    assert tg["units"] == {}  # nondimensional: no SI unit attribute
    with h5py.File(tmp_path / "tg.h5md") as f:
        assert "modules" not in f["h5md"]


def test_read_h5md_refuses_what_is_not_h5md(runs):
    with pytest.raises(InputError, match="is not an H5MD file"):
        warp_sph.read_h5md(runs["stoker"])
    with pytest.raises(InputError, match=r"no particle group 'gas' \(it has \['fluid', 'walls'\]\)"):
        warp_sph.read_h5md(runs["dam_break"][:-3] + ".h5md", group="gas")


def test_export_command_writes_h5md_and_refuses_a_checkpoint(runs, tmp_path, capsys):
    out = tmp_path / "tg.h5md"
    assert cli.main(["export", runs["taylor_green"], "--format", "h5md", "--out", str(out)]) == 0
    assert str(out) in capsys.readouterr().out and warp_sph.read_h5md(str(out))["position"].shape[0] == 3
    assert cli.main(["export", str(tmp_path / "none.h5"), "--format", "h5md"]) == 2
    assert "no such run file" in capsys.readouterr().err


def test_figures_label_fields_with_their_units(runs):
    pytest.importorskip("matplotlib")
    from warp_sph.tools.runplot import diagnostics_figure, particles_figure

    back = warp_sph.read_result(runs["dam_break"])
    labels = [ax.get_ylabel() for ax in particles_figure(back, "pressure").axes]
    assert "pressure [kg m-1 s-2]" in labels
    diag = {ax.get_label(): ax for ax in diagnostics_figure(back).axes}
    assert diag["diagnostic max_velocity"].get_ylabel() == "[m s-1]"
    assert diag["diagnostic max_velocity"].get_xlabel() == "t [s]"
