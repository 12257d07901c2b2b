"""Run files: HDF5 round trip, XDMF time series read back with meshio, restart bit-identical to the
uninterrupted run on the CPU, atomic writes, no output unless asked, failures written with the last good
state, and `warp-sph info`."""

import json
import os

import numpy as np
import pytest

import warp_sph
from warp_sph import InputError, cli
from warp_sph import io as run_io
from warp_sph.io import runfile


def test_result_round_trip_and_xdmf(tmp_path):
    meshio = pytest.importorskip("meshio")
    path = tmp_path / "stoker.h5"
    r = warp_sph.simulate("stoker", dx=0.06, output=str(path), output_interval=0.5)
    back = run_io.read_result(str(path))
    assert back.case == "stoker" and back.status == "ok" and back.steps == r.steps and back.time == r.time
    assert back.errors == r.errors and back.operators == r.operators
    for k, v in r.fields.items():
        np.testing.assert_array_equal(back.fields[k], v)
    np.testing.assert_array_equal(back.diagnostics["mass"], r.diagnostics["mass"])
    assert [s[0] for s in back.snapshots] == [0.0, 0.5, 1.0, 1.5]  # steps land on the output times
    m = back.manifest
    assert m["warp"] and m["warp_sph"] == warp_sph.__version__ and m["dtype"] == "float64" and m["seed"] == 0
    assert m["params"]["dx"] == 0.06
    with meshio.xdmf.TimeSeriesReader(str(tmp_path / "stoker.xdmf")) as rd:
        points, cells = rd.read_points_cells()
        assert points.shape == (r.particles, 3) and rd.num_steps == 4
        for k in range(rd.num_steps):
            t, pdata, _ = rd.read_data(k)
            assert t == back.snapshots[k][0]
            assert {"depth", "discharge", "velocity", "surface", "bed", "weight"} <= set(pdata)
            np.testing.assert_array_equal(pdata["depth"], back.snapshots[k][2]["depth"])


@pytest.mark.parametrize("extra", [{}, {"order": 2, "flux": "lacome", "h_variation": 0.2},
                                   {"lagrangian": True, "jitter": 0.2, "dx": 0.1, "order": 1}])
def test_restart_is_bit_identical(tmp_path, extra):
    extra = dict(extra)
    ops = {"flux": extra.pop("flux")} if "flux" in extra else None
    extra.setdefault("dx", 0.06)  # the moving-particle variant at 0.1: its 80 warm-started iterations per step
    full = warp_sph.simulate("stoker", operators=ops, **extra)
    ck = str(tmp_path / "ck.h5")
    part = warp_sph.simulate("stoker", operators=ops, checkpoint=ck, max_steps=60, **extra)
    assert part.steps == 60 and part.time < full.time
    rest = warp_sph.simulate("stoker", restart=ck, max_steps=0)
    assert rest.steps == full.steps and rest.time == full.time
    for k in ("depth", "discharge", "x", "weight"):
        assert np.array_equal(rest.fields[k], full.fields[k]), k
    assert rest.errors == full.errors
    np.testing.assert_array_equal(rest.diagnostics["mass"], full.diagnostics["mass"])


def test_writes_are_atomic(tmp_path, monkeypatch):
    path = tmp_path / "run.h5"
    first = warp_sph.simulate("stoker", dx=0.1, output=str(path))
    before = path.read_bytes()
    second = warp_sph.simulate("stoker", dx=0.05)

    def crash(fields):
        raise KeyboardInterrupt("killed while writing")

    monkeypatch.setattr(runfile, "_position3", crash)
    with pytest.raises(KeyboardInterrupt):
        run_io.write_result(second, str(path))
    assert path.read_bytes() == before  # the previous file is intact
    assert run_io.read_result(str(path)).particles == first.particles
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.h5", "run.xdmf"]  # no temporary left behind


def test_no_output_unless_asked(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    warp_sph.simulate("stoker", dx=0.1)
    assert list(tmp_path.iterdir()) == []


def test_failed_run_keeps_the_last_good_state(tmp_path):
    path = tmp_path / "boom.h5"
    r = warp_sph.simulate("stoker", dx=0.06, cfl=4.0, output=str(path), diag_every=5)
    assert r.status == "failed"
    back = run_io.read_result(str(path))
    assert back.status == "failed" and back.failure["field"] == "depth" and back.failure["step"] == r.failure["step"]
    assert np.all(np.isfinite(back.fields["depth"])) and np.all(back.fields["depth"] >= 0)
    assert len(back.diagnostics["t"]) >= 1
    assert back.failure["last_good_time"] <= back.failure["time"]


def test_info_and_bad_files(tmp_path, capsys):
    path = tmp_path / "r.h5"
    warp_sph.simulate("ritter", dx=0.1, output=str(path))
    assert cli.main(["info", str(path), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["case"] == "ritter" and d["status"] == "ok" and "front_error" in d["errors"] and "depth" in d["fields"]
    (tmp_path / "junk.txt").write_text("not hdf5")
    assert cli.main(["info", str(tmp_path / "junk.txt")]) == 2
    assert "corrupt or truncated HDF5 file" in capsys.readouterr().err
    with pytest.raises(InputError, match="restart file .* not found"):
        warp_sph.simulate("stoker", restart=str(tmp_path / "missing.h5"))
    with pytest.raises(InputError, match="not a warp-sph checkpoint"):
        warp_sph.simulate("stoker", restart=str(path))
    ck = str(tmp_path / "ck.h5")
    warp_sph.simulate("stoker", dx=0.1, checkpoint=ck, max_steps=10)
    with pytest.raises(InputError, match="is a run of case 'stoker', not 'ritter'"):
        warp_sph.simulate("ritter", restart=ck)
    assert os.path.exists(ck)
