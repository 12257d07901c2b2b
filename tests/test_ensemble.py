"""Issue #39 item 5, ensembles: warp_sph.simulate_together runs several simulations at once on one device (a CUDA
stream each, chunks interleaved; on the CPU they take turns) and gives each the result simulate() gives it, bit for
bit — a failed, a suspect and an ok run side by side; the study executor "together" gives the serial rows' errors
without timings of their own."""

import math

import numpy as np
import pytest

import warp_sph
from warp_sph import InputError

from conftest import DEVICE

RUNS = [dict(case="dam_break", dx=0.1, t_end=0.3), dict(case="taylor_green", dx=0.1, t_end=0.2),
        dict(case="ritter", dx=0.05),
        dict(case="dam_break", dx=0.1, c0=1.5, t_end=0.5),  # suspect: the Mach monitor
        dict(case="stoker", dx=0.06, cfl=10.0),  # fails at its first step (negative depth)
        dict(case="taylor_green", scheme="sph_ale", dx=0.1, t_end=0.1)]


def _same(a, b):
    assert (a.case, a.scheme, a.status, a.steps, a.time) == (b.case, b.scheme, b.status, b.steps, b.time)
    assert a.fields.keys() == b.fields.keys() and a.diagnostics.keys() == b.diagnostics.keys()
    for k in b.fields:
        assert np.array_equal(a.fields[k], b.fields[k]), k
    for k in b.diagnostics:
        assert np.array_equal(np.asarray(a.diagnostics[k]), np.asarray(b.diagnostics[k]), equal_nan=True), k
    assert a.errors == b.errors and a.suspect == b.suspect and a.failure == b.failure


def test_runs_together_equal_runs_one_by_one():
    together = warp_sph.simulate_together(RUNS, device=DEVICE)
    alone = [warp_sph.simulate(device=DEVICE, **r) for r in RUNS]
    assert [r.status for r in together] == ["ok", "ok", "ok", "suspect", "failed", "ok"]
    for a, b in zip(together, alone):
        _same(a, b)


def test_bad_runs_are_refused_before_any_is_built():
    with pytest.raises(InputError, match="run 1 of simulate_together names no case"):
        warp_sph.simulate_together([dict(case="ritter"), dict(dx=0.1)])
    with pytest.raises(InputError, match="not time-stepped"):
        warp_sph.simulate_together([dict(case="gradient_lattice", dx=0.1)])
    with pytest.raises(InputError, match="unknown case"):
        warp_sph.simulate_together([dict(case="ritter"), dict(case="nope")])


def test_the_together_executor_gives_the_serial_errors_without_timings():
    args = (["taylor_green", "gradient_lattice"], ["conservative"], [0.1, 0.05])
    kw = dict(repeats=1, progress=False, device=DEVICE, params={"t_end": 0.1})
    serial = warp_sph.study(*args, executor="serial", **kw)
    together = warp_sph.study(*args, executor="together", **kw)
    key = lambda r: (r["case"], r["dx"])  # noqa: E731
    s, t = {key(r): r for r in serial.rows}, {key(r): r for r in together.rows}
    assert s.keys() == t.keys() and len(s) == 4
    for k in s:
        errs = [c for c in s[k] if c.startswith("error_")]
        assert errs and all(s[k][c] == t[k][c] for c in errs if not math.isnan(s[k][c])), k
        assert s[k]["status"] == t[k]["status"] == "ok" and s[k]["steps"] == t[k]["steps"]
        timed = k[0] == "gradient_lattice"  # operator-level rows run one by one: they keep their timings
        assert math.isfinite(t[k]["wall_time_s"]) == timed
    assert all(r["case"] == "gradient_lattice" for r in together.pareto())  # untimed rows are not ranked by cost
