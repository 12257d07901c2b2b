"""Issue #38 item 3, accuracy monitors: a run that goes wrong without failing ends ``suspect`` with the reason
(monitor, field, step, time, particle) in its result, JSON, run file and a study's table; ``strict`` makes it a
failure; studies never rank it. Runs made to go wrong: the jittered variable-h Ritter dam break at order 2 with the
default flux (its front outruns every wave and its energy grows), a dam break whose sound speed is too low for weak
compressibility, and a fluid particle placed through the floor of the tank."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

import warp_sph
from warp_sph.io.runfile import info
from warp_sph.plugin import Monitor, build_solver
from warp_sph.run.monitors import check_row
from warp_sph.tools.analysis import convergence_orders, pareto_front

from conftest import DEVICE

#: the Ritter run of issue #38 (30 % jitter, h varying by 30 %, order 2, the default flux), to t = 0.5
# the flux that diverges on these particles (the default flux before issue 38: renormalised_conservative; the
# default consistent_linear converges there)
BAD_RITTER = dict(dx=0.05, order=2, jitter=0.3, h_variation=0.3, t_end=0.5,
                  operators={"flux": "renormalised_conservative"})


# ----------------------------------------------------------------------------------------- the checks


def test_monitor_kinds_compare_as_declared():
    first, row = {"m": 2.0, "e": 10.0, "u": 0.1}, {"m": 2.0 + 2e-9, "e": 10.5, "u": 0.7, "slot": 7}
    drift = Monitor("mass", "m", "drift", 1e-10, "round-off")
    growth = Monitor("energy", "e", "growth", 0.01, "dissipative", scale=100.0)
    above = Monitor("mach", "u", "above", 0.5, "weak compressibility", particle="slot")
    assert drift.value(row, first) == pytest.approx(1e-9)  # |2e-9| / |first|
    assert growth.value(row, first) == pytest.approx(0.005)  # (10.5 - 10) / scale 100: under its bound
    breaks = check_row([drift, growth, above], row, first, set())
    assert [b["monitor"] for b in breaks] == ["mass", "mach"]
    assert breaks[1]["slot"] == 7 and "mach: u = 0.7 > 0.5 (weak compressibility)" == breaks[1]["reason"]
    # a fall is never a growth; a monitor reported once is not reported again; a NaN value breaks
    assert check_row([growth], {"e": 0.0}, first, set()) == []
    assert check_row([drift], row, first, {"mass"}) == []
    assert check_row([above], {"u": math.nan}, first, set())[0]["monitor"] == "mach"
    with pytest.raises(ValueError, match="kind"):
        Monitor("x", "x", "sideways", 1.0, "")


# ------------------------------------------------------------------------------- shallow water


def test_jittered_ritter_at_order_two_is_suspect_not_ok(tmp_path):
    out = str(tmp_path / "ritter.h5")
    res = warp_sph.simulate("ritter", device=DEVICE, output=out, **BAD_RITTER)
    assert res.status == "suspect" and res.finished and res.failure is None
    names = [b["monitor"] for b in res.suspect]
    assert {"front_speed", "energy"} <= set(names), res.suspect
    b = res.suspect[names.index("front_speed")]
    assert b["field"] == "front_excess" and b["value"] > b["bound"] == 1.0 and 0 < b["time"] <= 0.5
    assert b["step"] > 0 and "2 sqrt(g h0)" in b["reason"]
    assert res.errors  # a suspect run's errors are still computed (and shown), never ranked
    assert json.loads(res.to_json())["suspect"][names.index("front_speed")]["monitor"] == "front_speed"
    back = warp_sph.read_result(out)
    assert back.status == "suspect" and [b["monitor"] for b in back.suspect] == names
    assert any("front_speed" in r for r in info(out)["suspect"])


def test_strict_turns_the_first_break_into_a_failure():
    res = warp_sph.simulate("ritter", device=DEVICE, strict=True, **BAD_RITTER)
    assert res.status == "failed" and res.failure["reason"].startswith("suspect (")
    assert res.failure["time"] < 0.5 and res.failure["field"] in ("energy", "front_excess", "mass")


def test_the_default_ritter_keeps_its_monitors_quiet():
    res = warp_sph.simulate("ritter", device=DEVICE, dx=0.05)
    assert res.status == "ok" and res.suspect == []
    fe = np.asarray(res.diagnostics["front_excess"])
    assert np.all(np.isfinite(fe)) and np.all(fe <= 1.0)  # the monitor looked (NaN where nothing started dry)
    assert res.diagnostics["energy"][-1] < res.diagnostics["energy"][0]  # the dam break dissipates


def test_open_boundaries_declare_no_conservation_monitors():
    solver = build_solver("bump_subcritical", device=DEVICE, dx=1.0)
    assert solver.monitors() == []  # water flows in and out: neither mass nor energy is closed
    assert {m.name for m in build_solver("stoker", device=DEVICE, dx=0.1).monitors()} == {"mass", "energy"}


# ---------------------------------------------------------------------------------------- tanks


def test_a_sound_speed_too_low_for_weak_compressibility_is_suspect():
    res = warp_sph.simulate("dam_break", device=DEVICE, dx=0.1, c0=1.5, t_end=0.5)
    assert res.status == "suspect"
    b = next(b for b in res.suspect if b["monitor"] == "mach")
    assert b["value"] > 0.5 and b["field"] == "mach" and 0 < b["time"] <= 0.5


def test_a_particle_through_the_floor_is_seen_with_its_id():
    solver = build_solver("dam_break", device=DEVICE, dx=0.1)
    names = {m.name for m in solver.monitors()}
    assert {"mass", "energy", "mach", "density", "wall_penetration"} <= names and "momentum" not in names
    assert solver.record()["through_walls"] == 0
    x = solver.x.numpy()
    slot = 5
    x[slot, 1] = -0.3 * solver.dx  # 0.3 dx below the floor's inner face (the first wall layer is at -dx / 2)
    solver.x.assign(x)
    row = solver.record()
    assert row["through_walls"] == 1 and int(row["through_walls_slot"]) == slot
    mon = next(m for m in solver.monitors() if m.name == "wall_penetration")
    assert mon.check(row, row)["slot"] == slot
    x[slot, 1] = -0.2 * solver.dx  # within the allowance (a centre sliding along the face dips a little)
    solver.x.assign(x)
    assert solver.record()["through_walls"] == 0


def test_momentum_is_watched_only_where_it_is_conserved():
    tg = build_solver("taylor_green", device=DEVICE, dx=0.1)
    assert "momentum" in {m.name for m in tg.monitors()}  # shifting moves positions only: momentum is kept
    taylor = build_solver("taylor_green", device=DEVICE, dx=0.1, shifting_correction="taylor")
    assert "momentum" not in {m.name for m in taylor.monitors()}  # the ALE correction changes it
    res = warp_sph.simulate("taylor_green", device=DEVICE, dx=0.1, t_end=0.2)
    assert res.status == "ok"
    p = np.asarray(res.diagnostics["momentum"])
    assert np.all(p / float(res.diagnostics["mass"][0]) < 1e-8)  # conserved to round-off: the bound is not loose


# --------------------------------------------------------------------------------- studies, CLI


def _row(status, dx, err, wall):
    return {"case": "ritter", "operators": "flux=x", "kernel": "wendland_c2", "dtype": "float64", "dim": 1,
            "device_name": "cpu", "pairing": "", "status": status, "dx": dx, "error_front_position": err,
            "wall_time_s": wall}


def test_studies_never_rank_a_suspect_run():
    rows = [_row("ok", 0.1, 0.2, 1.0), _row("ok", 0.05, 0.1, 2.0), _row("suspect", 0.025, 1e-6, 0.1)]
    front = pareto_front(rows, "front_position")
    assert all(r["status"] == "ok" for r in front) and len(front) == 2
    (o,) = convergence_orders(rows, "front_position")
    assert o["resolutions"] == 2 and o["order"] == pytest.approx(1.0)


def test_cli_prints_suspect_and_strict_exits_one():
    args = [sys.executable, "-m", "warp_sph", "run", "ritter", "--device", DEVICE, "--dx", "0.05", "--t-end", "0.5",
            "--jitter", "0.3", "--set", "order=2", "--set", "h_variation=0.3", "--slot",
            "flux=renormalised_conservative"]
    r = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "ritter [shallow_water]: suspect" in r.stdout and "SUSPECT from step" in r.stdout
    r = subprocess.run(args + ["--strict"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 1 and "FAILED" in r.stdout and "suspect (" in r.stdout
