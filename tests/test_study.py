"""Studies: the table (every column filled), convergence orders, the Pareto front, resume, failures
recorded (not raised), stability maps, files and the command line."""

import concurrent.futures
import csv
import json

import numpy as np
import pytest

import warp_sph
import warp_sph.base.config
from warp_sph import InputError
from warp_sph.tools import study as S
from warp_sph.tools.analysis import case_error, cost_at_accuracy, cost_to_reach
from warp_sph.tools.rows import COLUMNS
from warp_sph.tools.stability import stability_table
from warp_sph import cli

NUMERIC = ["dim", "particles", "dx", "h_dx", "wall_time_s", "warmup_s", "compile_time_s", "steps",
           "particle_steps_per_s", "repeats", "seed"]


@pytest.fixture(scope="module")
def two_by_two(tmp_path_factory):
    out = tmp_path_factory.mktemp("study")
    res = warp_sph.study(["gradient_lattice", "stoker"], ["conservative", "renormalised_conservative"], [0.06, 0.03],
                  repeats=2, executor="serial", out=str(out), progress=False)
    return res, out


def test_table_has_every_column_filled(two_by_two):
    res, _ = two_by_two
    assert len(res.rows) == 8
    for r in res.rows:
        for c in COLUMNS:
            assert c in r
        assert r["status"] == "ok" and r["failure"] == ""
        for c in NUMERIC:
            assert np.isfinite(float(r[c])), (c, r[c])
        errs = [c for c in r if c.startswith("error_")]
        assert errs and all(np.isfinite(r[c]) for c in errs)
        assert r["wall_time_s"] > 0 and r["particles"] > 0 and r["device"] == warp_sph.base.config.resolve_device(None)
        assert r["pairs"] > 0  # neighbour pairs evaluated (scheme rows: interacting pairs x steps)


def test_renormalised_converges_at_second_order_on_a_smooth_field():
    res = warp_sph.study(["gradient_lattice"], ["renormalised", "classic"], [1 / 16, 1 / 32, 1 / 64], repeats=1,
                  executor="serial", progress=False)
    orders = {o["operators"]: o["order"] for o in res.orders("l2")}
    assert 1.7 < orders["gradient=renormalised"] < 2.3, orders
    assert orders["gradient=classic"] < orders["gradient=renormalised"] - 0.5


def test_pareto_front_is_exactly_the_non_dominated_rows(two_by_two):
    res, _ = two_by_two
    front = res.pareto()
    keys = {r["key"] for r in front}
    for case in ("gradient_lattice", "stoker"):
        rows = [r for r in res.rows if r["case"] == case]
        col = case_error(rows, None)

        def dominates(a, b):
            return a[col] <= b[col] and a["wall_time_s"] <= b["wall_time_s"] and (
                a[col] < b[col] or a["wall_time_s"] < b["wall_time_s"])

        for r in rows:
            dominated = any(dominates(o, r) for o in rows)
            assert (r["key"] in keys) == (not dominated)
    assert front


def test_files_and_manifest(two_by_two):
    import h5py

    res, out = two_by_two
    with open(out / "table.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 8 and "error_h_l1" in rows[0] and "wall_time_s" in rows[0]
    with h5py.File(out / "study.h5") as f:
        assert f["rows/wall_time_s"].shape == (8,)
        man = json.loads(f.attrs["manifest"])
    assert man["warp"] and man["warp_sph"] and man["config"]["resolutions"] == [0.06, 0.03]
    assert json.loads((out / "manifest.json").read_text())["config"]["seed"] == 0


def test_resume_skips_finished_rows(tmp_path, monkeypatch):
    args = (["gradient_jittered"], ["classic", "renormalised"], [0.1, 0.05])
    full = warp_sph.study(*args, repeats=1, executor="serial", out=str(tmp_path), progress=False)
    assert full.skipped == 0 and len(full.rows) == 4
    # an interrupted study: keep two finished rows and half a line
    lines = (tmp_path / "rows.jsonl").read_text().splitlines()
    (tmp_path / "rows.jsonl").write_text("\n".join(lines[:2]) + "\n" + lines[2][:40])
    calls = []
    real = S.run_row
    monkeypatch.setattr(S, "run_row", lambda cfg: calls.append(cfg["key"]) or real(cfg))
    again = warp_sph.study(*args, repeats=1, executor="serial", out=str(tmp_path), progress=False)
    assert again.skipped == 2 and len(calls) == 2 and len(again.rows) == 4
    assert [r["key"] for r in again.rows] == [r["key"] for r in full.rows]
    monkeypatch.setattr(S, "run_row", lambda cfg: pytest.fail("a finished row was recomputed"))
    assert warp_sph.study(*args, repeats=1, executor="serial", out=str(tmp_path), progress=False).skipped == 4


def test_failures_and_refusals_are_rows():
    res = warp_sph.study(["stoker"], ["conservative", "classic"], [0.06], params={"cfl": 10.0}, repeats=1,
                  executor="serial", progress=False)
    failed, refused = res.rows
    assert failed["status"] == "failed" and 0 < failed["time_to_failure"] < 1.5
    info = json.loads(failed["failure"])
    assert info["field"] == "depth" and info["step"] >= 1 and "particle" in info
    assert refused["status"] == "refused" and "not conservative" in refused["failure"]


def test_a_solve_that_cannot_converge_is_a_failed_row_not_a_crash(monkeypatch):
    # a row-sum correction that stalls at set-up raises ConvergenceError inside simulate: the study recorded no
    # row and stopped at it (found by bench/ensembles.py on an H200: float32 consistent_linear on Taylor-Green)
    from warp_sph.tools import rows as R

    real = R.simulate

    def stalls(case, operators=None, **params):
        if operators.get("gradient") == "conservative":
            raise warp_sph.ConvergenceError("conservative: the row-sum correction stalled at residual 0.8")
        return real(case, operators=operators, **params)

    monkeypatch.setattr(R, "simulate", stalls)
    res = warp_sph.study(["gradient_lattice"], ["conservative", "classic"], [0.1], repeats=1, executor="serial",
                         progress=False)
    failed, ok = res.rows
    assert failed["status"] == "failed" and failed["time_to_failure"] == 0.0
    assert "stalled at residual" in json.loads(failed["failure"])["reason"] and ok["status"] == "ok"


def test_any_executor_works():
    with concurrent.futures.ThreadPoolExecutor(max_workers=1) as ex:
        res = warp_sph.study(["gradient_lattice"], ["classic"], [0.1, 0.05], repeats=1, executor=ex, progress=False)
    assert [r["status"] for r in res.rows] == ["ok", "ok"]


def _nan_as_none(table):
    return [{k: None if isinstance(v, float) and np.isnan(v) else v for k, v in line.items()} for line in table]


def test_stability_map(tmp_path, monkeypatch):
    args = ("stoker", ["conservative", "renormalised_conservative", "classic"])
    kw = dict(sweep="cfl", values=[0.5, 10.0], params={"dx": 0.1}, progress=False)
    res = warp_sph.stability(*args, out=str(tmp_path), **kw)
    for op in ("flux=conservative", "flux=renormalised_conservative"):
        m = res["map"][op]
        assert m["stable_up_to"] == 0.5 and m["failed_at"] == 10.0 and m["time_to_failure"] > 0
        assert m["failure"]["field"] == "depth" and m["failure"]["particle"] >= 0
    assert "not conservative" in res["map"]["flux=classic"]["refused"]
    assert len(res["rows"]) == 6
    # the map as files, read back equal: HDF5 whole, CSV as its table (and the map rebuilt from it)
    table = _nan_as_none(stability_table(res))
    h5 = warp_sph.read_stability_map(str(tmp_path / "stability.h5"))
    assert h5["map"] == res["map"] and _nan_as_none(h5["table"]) == table
    assert h5["sweep"] == "cfl" and h5["values"] == [0.5, 10.0] and h5["case"] == "stoker"
    failed = [line for line in h5["table"] if line["status"] == "failed"]
    assert len(failed) == 2 and all(line["failure_field"] == "depth" and line["failure_step"] >= 1 for line in failed)
    csv_back = warp_sph.read_stability_map(str(tmp_path / "stability.csv"))
    assert _nan_as_none(csv_back["table"]) == table
    for op, m in csv_back["map"].items():
        ref = res["map"][op]
        assert {k: v for k, v in m.items() if k != "failure"} == {k: v for k, v in ref.items() if k != "failure"}
        if "failure" in ref:
            assert m["failure"] == {k: ref["failure"][k] for k in ("step", "time", "particle", "field", "reason")}
    # resumable like a study: the same map again runs nothing
    monkeypatch.setattr(S, "run_row", lambda cfg: pytest.fail("a finished row was recomputed"))
    again = warp_sph.stability(*args, out=str(tmp_path), **kw)
    assert again["map"] == res["map"]
    with pytest.raises(InputError, match="not a warp-sph stability map"):
        warp_sph.read_stability_map(str(tmp_path / "study.h5"))


def test_stability_map_of_pairings_and_files_beside_the_figure(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    png = tmp_path / "map.png"
    assert cli.main(["stability", "taylor_green", "--pairings", "classic/conservative", "conservative/conservative",
                     "--sweep", "stiffness", "--values", "10", "--set", "dx=0.0625", "--set", "t_end=0.01",
                     "--plot", str(png), "--json", "--no-progress"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["files"] == [str(png), str(tmp_path / "map.csv"), str(tmp_path / "map.h5")]
    back = warp_sph.read_stability_map(str(tmp_path / "map.h5"))
    assert back["map"]["divergence=classic,pressure_gradient=conservative"]["stable_up_to"] == 10.0
    assert "not exact for constants" in back["map"]["divergence=conservative,pressure_gradient=conservative"][
        "refused"]
    assert [line["pairing"] for line in back["table"]] == ["classic/conservative", "conservative/conservative"]
    assert png.stat().st_size > 5_000


def test_plot(two_by_two, tmp_path):
    pytest.importorskip("matplotlib")
    res, _ = two_by_two
    path = res.plot(str(tmp_path / "study.png"))
    assert (tmp_path / "study.png").stat().st_size > 10_000 and path.endswith(".png")


def test_cli_study_with_toml(tmp_path, capsys):
    cfg = tmp_path / "s.toml"
    cfg.write_text('cases = ["gradient_truncated"]\noperators = ["classic", "renormalised"]\n'
                   'resolutions = [0.1, 0.05]\nrepeats = 1\n')
    assert cli.main(["study", "--config", str(cfg), "--out", str(tmp_path / "o"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["rows"]) == 4 and out["orders"] and out["skipped"] == 0
    bad = tmp_path / "b.toml"
    bad.write_text('cases = ["gradient_lattice"]\noperator = ["classic"]\n')
    assert cli.main(["study", "--config", str(bad)]) == 2
    assert "unknown key(s)" in capsys.readouterr().err
    assert cli.main(["study", "--cases", "stokr", "--operators", "classic", "--resolutions", "0.1"]) == 2


def test_wcsph_study_uses_the_pressure_gradient_slot():
    res = warp_sph.study(["taylor_green"], ["conservative", "classic"], [1 / 16], params={"t_end": 0.02}, repeats=1,
                  executor="serial", progress=False)
    ok, refused = res.rows
    assert ok["operators"] == "pressure_gradient=conservative" and ok["status"] == "ok"
    assert "error_velocity_l1" in ok and np.isfinite(ok["error_velocity_l1"])
    assert refused["status"] == "refused" and "not conservative" in refused["failure"]
    smap = warp_sph.stability("taylor_green", ["classic", "conservative"], sweep="c0", values=[10.0],
                          params={"dx": 1 / 16, "t_end": 0.01}, progress=False)["map"]
    assert "refused" in smap["pressure_gradient=classic"] and "refused" not in smap["pressure_gradient=conservative"]


def test_default_process_pool():
    # no executor given: a local pool of spawned processes (each starts its own Warp; kernels from the cache)
    res = warp_sph.study(["gradient_lattice", "stoker"], ["conservative"], [0.1, 0.05], repeats=1, workers=2, progress=False)
    assert [r["status"] for r in res.rows] == ["ok"] * 4
    serial = warp_sph.study(["gradient_lattice", "stoker"], ["conservative"], [0.1, 0.05], repeats=1, executor="serial",
                     progress=False)
    for a, b in zip(res.rows, serial.rows):
        assert a["key"] == b["key"]
        errs = [k for k in a if k.startswith("error_")]
        assert errs and all(a[k] == b[k] for k in errs)


# ------------------------------------------------------------------------------------- pairings (issue 16)


def test_pairings_vary_the_slots_together():
    res = warp_sph.study(["taylor_green"], pairings=["classic/conservative",
                                              "divergence=renormalised,pressure_gradient=renormalised_conservative",
                                              "conservative/conservative", "classic/conservative/x/y/z/w"],
                  resolutions=[1 / 16], params={"t_end": 0.02}, repeats=1, executor="serial", progress=False)
    by = {r["pairing"]: r for r in res.rows}
    assert list(by) == ["classic/conservative", "renormalised/renormalised_conservative", "conservative/conservative",
                        "classic/conservative/x/y/z/w"]
    assert by["classic/conservative"]["operators"] == "divergence=classic,pressure_gradient=conservative"
    assert by["renormalised/renormalised_conservative"]["operator"] == "renormalised_conservative"
    for p in ("classic/conservative", "renormalised/renormalised_conservative"):
        assert by[p]["status"] == "ok" and np.isfinite(by[p]["error_velocity_l1"]) and by[p]["device_name"]
    # the two pairings differ in both slots: their numbers differ
    assert by["classic/conservative"]["error_velocity_l1"] != by["renormalised/renormalised_conservative"][
        "error_velocity_l1"]
    assert by["conservative/conservative"]["status"] == "refused"
    assert "not exact for constants" in by["conservative/conservative"]["failure"]
    assert "names 6 operator(s)" in by["classic/conservative/x/y/z/w"]["failure"]
    # a pairing naming the same slots as an operator set is the same row (same key: it runs once)
    both = warp_sph.study(["taylor_green"], [{"divergence": "classic", "pressure_gradient": "conservative"}],
                   [1 / 16], pairings=["classic/conservative"], params={"t_end": 0.02}, repeats=1,
                   executor="serial", progress=False)
    assert len(both.rows) == 1 and both.rows[0]["key"] == by["classic/conservative"]["key"]


@pytest.mark.parametrize("bad, match", [("classic/", "separated by '/'"), ("divergence=", "slot=name"),
                                        ("classic/nosuch", "nosuch"),
                                        ("divergence=classic,divergence=classic", "twice")])
def test_bad_pairings_are_refused_before_running(bad, match, monkeypatch):
    monkeypatch.setattr(S, "run_row", lambda cfg: pytest.fail("ran"))
    with pytest.raises(InputError, match=match):
        warp_sph.study(["taylor_green"], pairings=[bad], resolutions=[1 / 16], executor="serial", progress=False)
    # a pairing that fits no case's scheme: every row refused, nothing run
    with pytest.raises(InputError, match="every row"):
        warp_sph.study(["taylor_green"], pairings=["flux=conservative"], resolutions=[1 / 16], executor="serial",
                progress=False)


def test_cli_pairings_and_cost_at_accuracy(tmp_path, capsys):
    argv = ["study", "--cases", "taylor_green", "--pairings", "classic/conservative",
            "renormalised/renormalised_conservative", "--resolutions", "0.0625", "0.04166666666666666",
            "--set", "t_end=0.02", "--repeats", "1", "--no-progress"]
    assert cli.main(argv + ["--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {r["pairing"] for r in out["rows"]} == {"classic/conservative", "renormalised/renormalised_conservative"}
    costs = out["cost_at_accuracy"]
    assert len(costs) == 2 and {c["pairing"] for c in costs} == {r["pairing"] for r in out["rows"]}
    eps = costs[0]["target"]
    primary = warp_sph.get_case("taylor_green").primary_error  # the error costs are taken on
    finest = [min(r[f"error_{primary}"] for r in out["rows"] if r["pairing"] == p)
              for p in ("classic/conservative", "renormalised/renormalised_conservative")]
    assert eps == max(finest)  # the default target: the finest error every pairing reaches
    assert all(c["status"] in ("interpolated", "upper_bound") and c["wall_time_s"] > 0 for c in costs)
    assert cli.main(argv + ["--target-error", "1e-9"]) == 0
    text = capsys.readouterr().out
    assert f"cost at equal accuracy, taylor_green: {primary} <= 1e-09 (given)" in text and "not reached" in text
    assert cli.main(argv + ["--target-error", "-1"]) == 2
    assert cli.main(argv + ["--target-error", "taylor_green=x"]) == 2


# ------------------------------------------------------------------------------- cost at equal accuracy


def test_cost_to_reach_interpolates_in_log_log_and_never_extrapolates():
    curve = [(0.1, 1e-2, 1.0, 100.0), (0.05, 1e-3, 10.0, 400.0), (0.025, 2e-3, 80.0, 1600.0)]
    mid = cost_to_reach(curve, 10 ** -2.5)
    assert mid["status"] == "interpolated"
    assert mid["wall_time_s"] == pytest.approx(10 ** 0.5) and mid["particles"] == pytest.approx(200.0)
    # a target the coarsest run already reaches: its cost as an upper bound, not an extrapolation
    easy = cost_to_reach(curve, 0.05)
    assert easy["status"] == "upper_bound" and easy["wall_time_s"] == 1.0
    # below every run: not reached (NaN), however close the last segment's slope points
    hard = cost_to_reach(curve, 9e-4)
    assert hard["status"] == "not_reached" and np.isnan(hard["wall_time_s"]) and np.isnan(hard["particles"])
    # the first crossing counts (the curve rises again after it)
    assert cost_to_reach(curve, 1.5e-3)["wall_time_s"] < 10.0


def test_cost_at_accuracy_per_curve_with_the_default_target():
    def row(op, dx, e, t, n):
        return {"case": "gradient_lattice", "operators": f"gradient={op}", "pairing": op, "kernel": "wendland_c2",
                "dtype": "float64", "dim": 2, "device_name": "CPU", "dx": dx, "status": "ok", "error_l2": e,
                "wall_time_s": t, "particles": n}

    rows = [row("a", 0.1, 1e-1, 1.0, 100), row("a", 0.05, 1e-2, 4.0, 400),
            row("b", 0.1, 3e-2, 2.0, 100), row("b", 0.05, 3e-3, 8.0, 400)]
    costs = {c["pairing"]: c for c in cost_at_accuracy(rows)}
    assert costs["a"]["target"] == costs["b"]["target"] == 1e-2  # max of the finest errors
    assert costs["a"]["status"] == "interpolated" and costs["a"]["wall_time_s"] == pytest.approx(4.0)
    assert costs["b"]["status"] == "interpolated"
    assert costs["b"]["wall_time_s"] == pytest.approx(2.0 * 4 ** (np.log(3) / np.log(10)))
    given = {c["pairing"]: c for c in cost_at_accuracy(rows, target={"gradient_lattice": 5e-3})}
    assert given["a"]["status"] == "not_reached" and given["b"]["target_from"] == "given"
    # rows of another card are another curve: never one curve across card types
    rows.append(row("a", 0.025, 1e-3, 0.5, 1600) | {"device_name": "GPU"})
    assert len(cost_at_accuracy(rows)) == 3
