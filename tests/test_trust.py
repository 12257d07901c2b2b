"""Issue #12, trustworthy runs: no hang, no lost or overwritten data, every bad input refused with exit code 2
(before anything is compiled), numerical failures with exit code 1, Ctrl-C with 130. Each test reproduces one
item of the issue: it failed on the code before the fix."""

import json
import os
import signal
import subprocess
import sys
import textwrap

import h5py
import numpy as np
import pytest

import warp_sph
from warp_sph import InputError, cli
from warp_sph import io as run_io
from warp_sph.io import runfile
from warp_sph import Solver

from conftest import DEVICE

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def strict_json(text: str):
    """json.loads that refuses NaN / Infinity (what strict JSON parsers do)."""
    def bad(name):
        raise ValueError(f"not strict JSON: {name}")
    return json.loads(text, parse_constant=bad)


@pytest.fixture
def no_compile(monkeypatch):
    """Fail the test if a solver gets as far as loading kernels (bad input must be refused before)."""
    def refuse(self, kernels):
        raise AssertionError("kernels were compiled before the bad input was refused")
    monkeypatch.setattr(Solver, "load", refuse)


def _same_snapshots(a, b):
    assert [s[:2] for s in a.snapshots] == [s[:2] for s in b.snapshots]
    for (_, _, fa), (_, _, fb) in zip(a.snapshots, b.snapshots):
        assert fa.keys() == fb.keys()
        for k in fa:
            assert np.array_equal(fa[k], fb[k]), k


# ------------------------------------------------------------------------------------------ 1. no hang


def test_output_interval_without_output_does_not_hang(tmp_path):
    # before: dt was clipped at an output time that advanced only when a file was written -> endless loop
    r = warp_sph.simulate("stoker", dx=0.1, output_interval=0.5, max_steps=2000)
    assert r.status == "ok" and r.time == 1.5 and r.steps < 400  # about 200 at order 2
    written = warp_sph.simulate("stoker", dx=0.1, output_interval=0.5, output=str(tmp_path / "r.h5"))
    assert written.steps == r.steps and np.array_equal(written.fields["depth"], r.fields["depth"])


def test_max_steps_counts_steps_taken(tmp_path):
    # before: idle steps at an output time counted against max_steps (600 asked, 392 taken)
    r = warp_sph.simulate("stoker", dx=0.06, output_interval=0.1, max_steps=60, t_end=100.0)
    assert r.steps == 60


def test_a_clock_that_stops_fails_the_run(monkeypatch, capsys):
    import warp as wp

    from warp_sph.run.clock import DeviceClock

    real = DeviceClock.choose

    def stuck(self, values):  # t + dt == t (dt below the resolution of t): dt and the step counter move on
        saved = wp.clone(self.clock)
        real(self, values)
        wp.copy(self.clock, saved, count=1)

    monkeypatch.setenv("WARP_SPH_GRAPH", "0")
    monkeypatch.setattr(DeviceClock, "choose", stuck)
    r = warp_sph.simulate("stoker", dx=0.1, max_steps=400)
    assert r.status == "failed" and r.failure["field"] == "time" and "time stopped advancing" in r.failure["reason"]
    assert r.steps < 400
    assert cli.main(["run", "stoker", "--dx", "0.1", "--set", "max_steps=400"]) == 1
    assert "time stopped advancing" in capsys.readouterr().out


def test_study_with_output_interval_does_not_hang():
    from warp_sph.tools import study as S

    res = S.study(["stoker"], ["conservative"], [0.1], params={"output_interval": "0.5", "max_steps": 2000},
                  repeats=1, executor="serial", progress=False)
    row = res.rows[0]  # to t_end = 1.5 in about 200 steps at order 2 (before: stuck at t = 0.5, ~70 steps, until
    assert row["status"] == "ok" and 180 < row["steps"] < 400  # max_steps)


# ------------------------------------------------------------------------------------ 2. restart overwrites


def test_restart_never_writes_over_its_source(tmp_path, capsys):
    out, ck = str(tmp_path / "run.h5"), str(tmp_path / "ck.h5")
    warp_sph.simulate("stoker", dx=0.1, output=out, checkpoint=ck, max_steps=10)
    before = {p: open(p, "rb").read() for p in (out, ck)}
    assert cli.main(["run", "stoker", "--restart", ck, "--json"]) == 0
    assert "writes no run file" in capsys.readouterr().err
    assert {p: open(p, "rb").read() for p in (out, ck)} == before  # neither the run file nor the checkpoint
    # asked explicitly: the checkpoint it started from is rewritten
    r = warp_sph.simulate("stoker", restart=ck, checkpoint=ck, max_steps=5)
    assert r.steps == 15 and run_io.read_checkpoint(ck)["counter"] == 15
    with pytest.raises(InputError, match="is the checkpoint this run restarts from"):
        warp_sph.simulate("stoker", restart=ck, output=ck)


def test_restart_refuses_an_earlier_t_end_and_warns_about_changes(tmp_path, capsys):
    ck = str(tmp_path / "ck.h5")
    part = warp_sph.simulate("stoker", dx=0.1, checkpoint=ck, max_steps=20)
    assert cli.main(["run", "stoker", "--restart", ck, "--t-end", str(part.time / 2)]) == 2
    assert "before the checkpoint's time" in capsys.readouterr().err
    with pytest.warns(warp_sph.RestartWarning, match="cfl: 0.0 -> 0.5"):
        r = warp_sph.simulate("stoker", restart=ck, cfl=0.5, max_steps=5)
    assert r.summary["restart"]["changed"] == {"cfl": [0.0, 0.5]}
    with pytest.warns(warp_sph.RestartWarning, match="operator flux"):
        r = warp_sph.simulate("stoker", restart=ck, operators={"flux": "lacome"}, max_steps=5)
    assert "operator flux" in r.summary["restart"]["changed"]
    assert cli.main(["run", "stoker", "--restart", ck, "--set", "dtype=float32", "--set", "max_steps=2"]) == 0
    err = capsys.readouterr().err
    assert "warning" in err and "dtype" in err


# ------------------------------------------------------------------------------- 3. restart with snapshots


RESTART_CASES = [("stoker", dict(dx=0.1, t_end=0.5, order=2)),
                 ("hydrostatic", dict(dx=0.1, t_end=0.2, reorder_every=20)),
                 ("dam_break", dict(dx=0.1, t_end=0.1, reorder_every=40))]


@pytest.mark.parametrize("snapshots", [True, False])
@pytest.mark.parametrize("case,kw", RESTART_CASES)
def test_restart_is_bit_identical_at_any_step(tmp_path, case, kw, snapshots):
    # a checkpoint off the diag_every (20) boundary, on the output-time clipping, the sort and the gravity ramp:
    # the restart gives the uninterrupted run's fields, diagnostics and snapshots (the earlier ones copied)
    kw = dict(kw, output_interval=0.05 if snapshots else 0.0)
    full = warp_sph.simulate(case, output=str(tmp_path / "full.h5"), **kw)
    ck = str(tmp_path / "ck.h5")
    part = warp_sph.simulate(case, output=str(tmp_path / "a.h5"), checkpoint=ck, max_steps=37, **kw)
    assert part.steps == 37 and part.time < full.time
    rest = warp_sph.simulate(case, restart=ck, output=str(tmp_path / "b.h5"), max_steps=0)
    assert rest.steps == full.steps and rest.time == full.time
    for k in full.fields:
        assert np.array_equal(rest.fields[k], full.fields[k]), k
    a, b = run_io.read_result(str(tmp_path / "full.h5")), run_io.read_result(str(tmp_path / "b.h5"))
    for k in a.diagnostics:
        assert np.array_equal(a.diagnostics[k], b.diagnostics[k], equal_nan=True), k
    _same_snapshots(a, b)
    if snapshots:  # the global grid k * interval, not restart time + k * interval
        interval = kw["output_interval"]
        assert [s[0] for s in b.snapshots[:-1]] == [k * interval for k in range(len(b.snapshots) - 1)]
    # the particle-steps per second of the steps this run took
    ran = rest.summary["restart"]["steps_run"]
    assert ran == full.steps - 37
    assert rest.particle_steps_per_s == pytest.approx(rest.particles * ran / rest.run_time_s)


def test_restart_appends_to_the_run_file_it_continues(tmp_path):
    kw = dict(dx=0.1, t_end=0.5, output_interval=0.1)
    full = warp_sph.simulate("stoker", output=str(tmp_path / "full.h5"), **kw)
    out, ck = str(tmp_path / "run.h5"), str(tmp_path / "ck.h5")
    warp_sph.simulate("stoker", output=out, checkpoint=ck, max_steps=23, **kw)
    warp_sph.simulate("stoker", restart=ck, output=out, max_steps=0)  # asked: the same run file, continued
    _same_snapshots(run_io.read_result(out), run_io.read_result(str(tmp_path / "full.h5")))
    assert not os.path.exists(run_io.partial_path(out))
    del full


# --------------------------------------------------------------------------------- 4. output not lost


@pytest.mark.parametrize("where", ["directory", "under_a_file", "checkpoint_directory"])
def test_unwritable_paths_are_refused_before_running(tmp_path, capsys, no_compile, where):
    (tmp_path / "afile").write_text("x")
    args = {"directory": ["--output", str(tmp_path)],
            "under_a_file": ["--output", str(tmp_path / "afile" / "run.h5")],
            "checkpoint_directory": ["--checkpoint", str(tmp_path)]}[where]
    assert cli.main(["run", "stoker", "--dx", "0.1", *args]) == 2
    err = capsys.readouterr().err
    assert "cannot write" in err and ("is a directory" in err or "not a directory" in err)


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write into a read-only folder")
def test_read_only_folder_is_refused(tmp_path, capsys, no_compile):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        assert cli.main(["run", "stoker", "--output", str(ro / "run.h5")]) == 2
        assert "cannot write" in capsys.readouterr().err
    finally:
        ro.chmod(0o755)


KILL_SCRIPT = textwrap.dedent("""
    import os, signal, sys
    import warp_sph
    from warp_sph import io as run_io
    real = run_io.RunWriter.snapshot
    def snapshot(self, t, step, fields):
        real(self, t, step, fields)
        if self.count == 3:  # killed at once, as by the OOM killer or kill -9, after the third snapshot
            os.kill(os.getpid(), signal.SIGKILL)
    run_io.RunWriter.snapshot = snapshot
    warp_sph.simulate("stoker", dx=0.1, output=sys.argv[1], output_interval=0.25, overwrite=True)
""")


def test_snapshots_survive_a_kill(tmp_path):
    out = tmp_path / "run.h5"
    old = warp_sph.simulate("stoker", dx=0.2, output=str(out))  # an earlier result at the same path
    before = out.read_bytes()
    proc = subprocess.run([sys.executable, "-c", KILL_SCRIPT, str(out)], capture_output=True, text=True,
                          timeout=300, cwd=str(tmp_path))
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    assert out.read_bytes() == before  # the finished file is replaced only by a finished run
    part = run_io.read_result(run_io.partial_path(str(out)))
    assert part.status == "running" and [s[0] for s in part.snapshots] == [0.0, 0.25, 0.5]
    ref = warp_sph.simulate("stoker", dx=0.1, t_end=0.5, output=str(tmp_path / "ref.h5"), output_interval=0.25)
    _same_snapshots(part, run_io.read_result(str(tmp_path / "ref.h5")))
    assert old.particles and ref.status == "ok"


def test_the_final_write_is_atomic(tmp_path, monkeypatch):
    out = tmp_path / "run.h5"
    warp_sph.simulate("stoker", dx=0.2, output=str(out))
    before = out.read_bytes()

    def crash(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(runfile, "write_xdmf", crash)
    with pytest.raises(OSError):
        warp_sph.simulate("stoker", dx=0.1, output=str(out), output_interval=0.5, overwrite=True)
    assert out.read_bytes() == before


# ---------------------------------------------------------------------------------------------- 5. Ctrl-C


def test_ctrl_c_writes_a_checkpoint_and_exits_130(tmp_path, monkeypatch, capsys):
    full = warp_sph.simulate("stoker", dx=0.1, t_end=0.5)
    ck = str(tmp_path / "ck.h5")
    calls = []

    def interrupt(self, t):
        calls.append(t)
        if len(calls) == 2:
            raise KeyboardInterrupt

    monkeypatch.setattr(Solver, "after_chunk", interrupt)
    assert cli.main(["run", "stoker", "--dx", "0.1", "--t-end", "0.5", "--checkpoint", ck]) == 130
    err = capsys.readouterr().err
    assert "interrupted at t = " in err and f"resume with --restart {ck}" in err and "Traceback" not in err
    monkeypatch.undo()
    with pytest.raises(warp_sph.RunInterrupted):  # the API raises a KeyboardInterrupt carrying where to resume
        monkeypatch.setattr(Solver, "after_chunk", interrupt)
        calls.clear()
        warp_sph.simulate("stoker", dx=0.1, t_end=0.5)
    monkeypatch.undo()
    rest = warp_sph.simulate("stoker", restart=ck)
    assert rest.steps == full.steps
    for k in full.fields:
        assert np.array_equal(rest.fields[k], full.fields[k]), k


def test_sigint_stops_at_the_next_chunk(tmp_path, monkeypatch):
    # a real SIGINT (the handler asks the loop to stop cleanly, then the last completed chunk is checkpointed)
    ck = str(tmp_path / "ck.h5")
    calls = []

    def send(self, t):
        calls.append(t)
        if len(calls) == 1:
            os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(Solver, "after_chunk", send)
    # a process started as a background job of a non-interactive shell ignores SIGINT (SIG_IGN), and the loop
    # respects a handler it did not install: give this test the interactive default
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(warp_sph.RunInterrupted) as exc:
            warp_sph.simulate("stoker", dx=0.1, checkpoint=ck)
    finally:
        signal.signal(signal.SIGINT, before)
    assert exc.value.checkpoint == ck and run_io.read_checkpoint(ck)["counter"] == exc.value.step == 20


# -------------------------------------------------------------------------------- bad input: exit code 2


BAD_RUNS = [
    (["stoker", "--dx", "0"], "dx must be a number > 0"),
    (["stoker", "--dx", "-0.1"], "dx must be a number > 0"),
    (["stoker", "--dx", "inf"], "not finite"),
    (["taylor_green", "--dx", "2"], "too large for case 'taylor_green'"),
    (["hydrostatic", "--dx", "3"], "too large for case 'hydrostatic'"),
    (["poiseuille", "--dx", "3"], "too large for case 'poiseuille'"),
    (["dam_break", "--dx", "2"], "too large for case 'dam_break'"),
    (["dam_break", "--set", "a=-1"], "a must be a number > 0"),
    (["taylor_green", "--set", "Re=0"], "Re must be a number > 0"),
    (["taylor_green", "--set", "Re=-100"], "Re must be a number > 0"),
    (["taylor_green", "--set", "c0=-5"], "c0 must be a number > 0"),
    (["taylor_green", "--set", "cfl=0"], "cfl must be a number > 0"),
    (["taylor_green", "--set", "cfl=-0.5"], "cfl must be a number > 0"),
    (["stoker", "--set", "dt_max=0"], "dt_max must be a number > 0"),
    (["dam_break", "--set", "g=0"], "g must be a number > 0"),
    (["hydrostatic", "--set", "g=0"], "g must be a number > 0"),
    (["stoker", "--set", "g=0"], "g must be a number > 0"),
    (["stoker", "--t-end", "-1"], "t_end must be a number > 0"),
    (["stoker", "--jitter", "0.9"], r"jitter must be a number in \[0, 0.5\)"),
    (["taylor_green", "--jitter", "-1"], r"jitter must be a number in \[0, 0.5\)"),
    (["stoker", "--output-interval", "-1"], "output_interval must be a number >= 0"),
    (["stoker", "--checkpoint-every", "-5"], "checkpoint_every must be an integer >= 0"),
    (["taylor_green", "--set", "reorder_every=-3"], "reorder_every must be an integer >= 0"),
    (["stoker", "--set", "max_steps=1.5"], "max_steps must be an integer >= 0.*not a whole number"),
    (["taylor_green", "--set", "shifting=maybe"], "shifting must be a boolean"),
    (["taylor_green", "--set", "diffusion=moltini"], "Did you mean 'molteni'"),
    (["stoker", "--set", "order=3"], "order must be 1 or 2"),
    (["stoker", "--set", "cfl"], "--set expects KEY=VALUE"),
    (["taylor_green", "--fields", "velocity,presure"], "unknown output field.*Did you mean 'pressure'"),
    (["stoker", "--fields", "dpeth"], "unknown output field of scheme 'shallow_water' 'dpeth'.*depth, discharge"),
    (["stoker", "--set", "hr=2"], "must be below the upstream depth"),
]


@pytest.mark.parametrize("argv,message", BAD_RUNS, ids=[" ".join(a) for a, _ in BAD_RUNS])
def test_bad_run_input_exit_2_before_compiling(argv, message, capsys, no_compile):
    assert cli.main(["run", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("warp-sph: error: ") and err.count("\n") == 1 and "Traceback" not in err
    import re

    assert re.search(message, err), err


@pytest.mark.parametrize("word,value", [("true", True), ("1", True), ("yes", True), ("on", True), ("FALSE", False),
                                        ("0", False), ("no", False), ("off", False)])
def test_boolean_words(word, value):
    p, _ = warp_sph.check_run("taylor_green", shifting=word)
    assert p["shifting"] is value


def test_bad_input_of_the_other_commands(tmp_path, capsys, monkeypatch):
    from warp_sph.tools import study as S

    monkeypatch.setattr(S, "run_row", lambda cfg: pytest.fail("a row ran although the study was refused"))
    (tmp_path / "afile").write_text("x")
    for argv, message in [(["verify", "classic", "--levels", "0"], "--levels must be >= 2"),
                          (["study", "--cases", "stoker", "--operators", "conservative", "--resolutions", "0"],
                           "resolutions must be particle spacings dx > 0"),
                          (["study", "--cases", "stoker", "--operators", "conservative", "--resolutions", "0.1",
                            "--set", "nope=1"], "every row of this study would be refused.*unknown parameter"),
                          (["stability", "stoker", "--operators", "conservative", "--set", "cfl"],
                           "--set expects KEY=VALUE"),
                          (["stability", "stoker", "--operators", "conservative", "--sweep", "stiffness"],
                           "every row of this stability map would be refused.*'c0'"),
                          (["study", "--cases", "stoker", "--operators", "conservative", "--resolutions", "0.1",
                            "--out", str(tmp_path / "afile")], "cannot write"),
                          (["stability", "stoker", "--operators", "conservative", "--out", str(tmp_path / "afile")],
                           "cannot write"),
                          (["study", "--cases", "stoker", "--operators", "conservative", "--resolutions", "0.1",
                            "--plot", str(tmp_path)], "cannot write")]:
        assert cli.main(argv) == 2, argv
        err = capsys.readouterr().err
        assert message.split(".*")[0] in err and "Traceback" not in err, (argv, err)


@pytest.mark.parametrize("kind", ["truncated", "garbage", "empty"])
def test_corrupt_hdf5_files(tmp_path, capsys, kind):
    ck = tmp_path / "ck.h5"
    warp_sph.simulate("stoker", dx=0.2, checkpoint=str(ck), max_steps=5)
    data = ck.read_bytes()
    bad = tmp_path / "bad.h5"
    bad.write_bytes({"truncated": data[: len(data) // 2], "garbage": os.urandom(4096), "empty": b""}[kind])
    for argv in (["info", str(bad)], ["run", "stoker", "--restart", str(bad)]):
        assert cli.main(argv) == 2
        err = capsys.readouterr().err
        assert "corrupt or truncated HDF5 file" in err and "not an HDF5 file" not in err


def test_fields_are_honoured_by_both_schemes(tmp_path):
    for case, fields in (("taylor_green", "velocity"), ("stoker", "depth,velocity")):
        out = str(tmp_path / f"{case}.h5")
        warp_sph.simulate(case, dx=0.1 if case == "stoker" else 1 / 16, t_end=0.02, output=out, output_interval=0.01,
                          output_fields=fields)
        back = run_io.read_result(out)
        assert all(set(s[2]) == {"x", *fields.split(",")} for s in back.snapshots)


# ----------------------------------------------------------------------------------------- files


def test_a_corrupted_checkpoint_is_refused(tmp_path):
    ck = str(tmp_path / "ck.h5")
    warp_sph.simulate("stoker", dx=0.1, checkpoint=ck, max_steps=10)
    with h5py.File(ck, "r") as f:
        ds = f["state/m"]
        offset = ds.id.get_chunk_info(0).byte_offset if ds.chunks else ds.id.get_offset()
    with open(ck, "r+b") as fh:  # 4 KiB of random bytes over the state
        fh.seek(offset)
        fh.write(np.random.default_rng(1).bytes(min(4096, os.path.getsize(ck) - offset)))
    with pytest.raises(InputError, match="checkpoint .* is corrupt"):
        warp_sph.simulate("stoker", restart=ck)
    # and a change the HDF5 checksums cannot see (an attribute): the stored SHA-256 catches it
    ck2 = str(tmp_path / "ck2.h5")
    warp_sph.simulate("stoker", dx=0.1, checkpoint=ck2, max_steps=10)
    with h5py.File(ck2, "r+") as f:
        f.attrs["counter"] = 3
    with pytest.raises(InputError, match="do not match their checksum"):
        warp_sph.simulate("stoker", restart=ck2)


def _xdmf_refs(path):
    import re

    return re.findall(r">([^<>:]+\.h5):(/[^<]+)</DataItem>", open(path).read())


def test_xdmf_matches_its_hdf5_with_and_without_snapshots(tmp_path):
    meshio = pytest.importorskip("meshio")
    out = tmp_path / "run.h5"
    warp_sph.simulate("stoker", dx=0.1, output=str(out), output_interval=0.25)
    warp_sph.simulate("stoker", dx=0.1, output=str(out), overwrite=True)  # fewer groups now: the XDMF follows
    refs = _xdmf_refs(tmp_path / "run.xdmf")
    with h5py.File(out) as f:
        assert refs and all(name == "run.h5" and grp in f for name, grp in refs)
    with meshio.xdmf.TimeSeriesReader(str(tmp_path / "run.xdmf")) as rd:
        points, _ = rd.read_points_cells()
        t, pdata, _ = rd.read_data(0)
    back = run_io.read_result(str(out))
    assert rd.num_steps == 1 and t == back.time and np.array_equal(pdata["depth"], back.fields["depth"])


def test_orphan_temporaries_are_removed_by_the_next_write(tmp_path):
    out, ck = tmp_path / "run.h5", tmp_path / "ck.h5"
    dead = 2 ** 22 + 12345  # no such process
    for p in (out, ck, tmp_path / "run.xdmf"):
        (tmp_path / f"{p.name}.tmp-{dead}").write_bytes(b"half a file")
    warp_sph.simulate("stoker", dx=0.2, output=str(out), checkpoint=str(ck), max_steps=3)
    assert not [p for p in os.listdir(tmp_path) if ".tmp-" in p]


def test_positions_walls_and_float32_reach_the_viewers(tmp_path):
    meshio = pytest.importorskip("meshio")
    out = tmp_path / "db.h5"
    r = warp_sph.simulate("dam_break", dx=0.1, t_end=0.05, output=str(out), output_interval=0.025, dtype="float32")
    back = run_io.read_result(str(out))
    with h5py.File(out) as f:
        assert f["final/velocity"].dtype == np.float32 and f["snapshots/000001/x"].dtype == np.float32
        assert f["diagnostics/t"].dtype == np.float64
    nw = r.summary["wall_particles"]
    assert back.walls["x"].shape == (nw, 2) and set(back.walls) >= {"x", "pressure", "density"}
    with meshio.xdmf.TimeSeriesReader(str(tmp_path / "db.xdmf")) as rd:
        points, _ = rd.read_points_cells()
        assert points.shape == (r.particles, 3)
        for k in range(rd.num_steps):  # the positions of every step, not the step-0 geometry only
            t, pdata, _ = rd.read_data(k)
            np.testing.assert_array_equal(pdata["position"][:, :2], back.snapshots[k][2]["x"])
    assert "walls" in open(tmp_path / "db.xdmf").read()
    kept = warp_sph.simulate("dam_break", dx=0.1, t_end=0.05, output=str(tmp_path / "d64.h5"), dtype="float32",
                             output_dtype="float64")
    with h5py.File(tmp_path / "d64.h5") as f:
        assert f["final/velocity"].dtype == np.float64
    assert kept.status == "ok"


def test_vtu_export_reads_back(tmp_path, capsys):
    meshio = pytest.importorskip("meshio")
    out = tmp_path / "db.h5"
    assert cli.main(["run", "dam_break", "--dx", "0.1", "--t-end", "0.05", "--output", str(out),
                     "--output-interval", "0.025", "--format", "vtu"]) == 0
    back = run_io.read_result(str(out))
    pvd = open(tmp_path / "db.pvd").read()
    files = [line.split('file="')[1].split('"')[0] for line in pvd.splitlines() if "file=" in line]
    fluid = [f for f in files if "walls" not in f]
    assert len(fluid) == len(back.snapshots) == 3 and "db_walls.vtu" in files
    for (t, _, fields), name in zip(back.snapshots, fluid):
        m = meshio.read(tmp_path / name)
        np.testing.assert_array_equal(m.points[:, :2], fields["x"])
        np.testing.assert_array_equal(m.point_data["pressure"], fields["pressure"])
        np.testing.assert_array_equal(m.point_data["velocity"][:, :2], fields["velocity"])
    assert meshio.read(tmp_path / "db_walls.vtu").points.shape[0] == back.walls["x"].shape[0]


def test_git_revision_is_recorded(tmp_path, monkeypatch, capsys):
    from warp_sph import _version

    monkeypatch.setattr(_version, "_REVISION", _version._UNSET)
    build_info = type(sys)("warp_sph._build_info")
    build_info.GIT_REVISION = "0123abcd"  # what setup.py's build step writes into a wheel
    monkeypatch.setitem(sys.modules, "warp_sph._build_info", build_info)
    out = str(tmp_path / "r.h5")
    warp_sph.simulate("stoker", dx=0.2, output=out, max_steps=2)
    assert run_io.read_result(out).manifest["git_revision"] == "0123abcd"
    assert cli.main(["info", out]) == 0 and "0123abcd" in capsys.readouterr().out
    assert cli.main(["info", "--json"]) == 0 and strict_json(capsys.readouterr().out)["git_revision"] == "0123abcd"
    from warp_sph.tools import study as S

    res = S.study(["gradient_lattice"], ["classic"], [0.1], repeats=1, executor="serial", progress=False,
                  out=str(tmp_path / "s"))
    assert res.manifest["git_revision"] == "0123abcd"
    assert json.loads((tmp_path / "s" / "manifest.json").read_text())["git_revision"] == "0123abcd"


def test_the_build_step_writes_the_revision(tmp_path):
    if not os.path.isdir(os.path.join(ROOT, ".git")):
        pytest.skip("not a git checkout")
    proc = subprocess.run([sys.executable, "setup.py", "-q", "build_py", "--build-lib", str(tmp_path)], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    text = (tmp_path / "warp_sph" / "_build_info.py").read_text()
    rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    assert f"GIT_REVISION = '{rev}" in text


def test_json_is_strict_everywhere(tmp_path, capsys):
    # a dam break stopped before the first measured point has front_error = NaN
    assert cli.main(["run", "dam_break", "--dx", "0.1", "--t-end", "0.02", "--json"]) == 0
    d = strict_json(capsys.readouterr().out)
    assert d["errors"]["front_error"] is None
    assert cli.main(["study", "--cases", "dam_break", "--operators", "conservative", "--resolutions", "0.1",
                     "--set", "t_end=0.02", "--repeats", "1", "--json"]) == 0
    d = strict_json(capsys.readouterr().out)
    assert d["rows"][0]["error_front_error"] is None and isinstance(d["rows"][0]["params"], dict)
    assert cli.main(["stability", "stoker", "--operators", "conservative", "--values", "0.5", "20",
                     "--set", "dx=0.1", "--json"]) == 0
    d = strict_json(capsys.readouterr().out)
    failure = d["map"]["flux=conservative"]["failure"]
    assert isinstance(failure, dict) and failure["field"] == "depth"
    assert cli.main(["verify", "classic", "--dims", "1", "--levels", "2", "--json"]) == 0
    strict_json(capsys.readouterr().out)


# ---------------------------------------------------------------------------------- command line


def test_module_entry_point_version_and_no_cuda_warning(tmp_path, cpu_compiler):
    # the command line's default device is the CPU
    env = dict(os.environ)
    env.pop("WARP_SPH_DEVICE", None)
    env.pop("WARP_SPH_VERBOSE", None)
    proc = subprocess.run([sys.executable, "-m", "warp_sph", "run", "stoker", "--dx", "0.2", "--t-end", "0.1"],
                          capture_output=True, text=True, timeout=300, env=env, cwd=str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    assert "CUDA driver" not in proc.stderr and "stoker [shallow_water]: ok" in proc.stdout
    assert cli.main is not None
    with pytest.raises(SystemExit) as exc:
        cli.main(["--version"])
    assert exc.value.code == 0


def test_version_flag(capsys):
    with pytest.raises(SystemExit):
        cli.main(["--version"])
    assert capsys.readouterr().out.strip() == f"warp-sph {warp_sph.__version__}"


def test_every_option_has_help():
    parser = cli.build_parser()
    subs = next(a for a in parser._actions if a.dest == "command").choices
    for name in ("info", "stability", "run", "study", "verify", "list"):
        for action in subs[name]._actions:
            assert action.help, (name, action.dest)


def test_progress_is_forced_on_and_off(capsys):
    assert cli.main(["run", "stoker", "--dx", "0.2", "--t-end", "0.3", "--progress"]) == 0
    err = capsys.readouterr().err
    assert "elapsed" in err and "ETA" in err and "% of t_end" in err
    assert cli.main(["run", "stoker", "--dx", "0.2", "--t-end", "0.3", "--no-progress"]) == 0
    assert capsys.readouterr().err == ""
    assert cli.main(["verify", "classic", "--dims", "1", "--levels", "2", "--progress"]) == 0
    err = capsys.readouterr().err
    assert "[verify 1/1, 100 %" in err and "ETA" in err
    assert cli.main(["study", "--cases", "gradient_lattice", "--operators", "classic", "--resolutions", "0.1",
                     "--repeats", "1", "--progress"]) == 0
    err = capsys.readouterr().err
    assert "[study 1/1, 100 %" in err and "elapsed" in err


def test_human_output_has_no_python_reprs_and_lists_terms_and_passes(tmp_path, capsys):
    out = str(tmp_path / "db.h5")
    assert cli.main(["run", "dam_break", "--dx", "0.1", "--t-end", "0.02", "--output", out]) == 0
    text = capsys.readouterr().out
    assert "{'" not in text and "terms: gravity, artificial_viscosity, diffusion_molteni, walls" in text
    assert "passes: eos, walls, correction matrix, interaction" in text
    assert cli.main(["info", out]) == 0
    text = capsys.readouterr().out
    assert "{'" not in text and "divergence = renormalised" in text


def test_operator_means_the_primary_slot(capsys):
    # before: --operator set every slot (renormalised_conservative as divergence: refused)
    assert cli.main(["run", "taylor_green", "--dx", "0.0625", "--t-end", "0.01", "--operator",
                     "conservative", "--json"]) == 0
    d = strict_json(capsys.readouterr().out)
    assert d["operators"] == {"divergence": "renormalised", "pressure_gradient": "conservative",
                              "viscosity": "morris_normalised"}
    r = warp_sph.simulate("taylor_green", operators="conservative", dx=1 / 16, t_end=0.01)
    assert r.operators == d["operators"]


def test_failure_thresholds_are_parameters():
    r = warp_sph.simulate("hydrostatic", dx=0.1, t_end=0.5, fail_density_above=1.001)
    assert r.status == "failed" and r.failure["reason"] == "density outside [0.5, 1.001] rho0"
    assert warp_sph.simulate("hydrostatic", dx=0.1, t_end=0.1).status == "ok"
    r = warp_sph.simulate("stoker", dx=0.1, fail_depth_below=0.6)
    assert r.status == "failed" and r.failure["reason"] == "depth below 0.6" and r.failure["step"] == 1


def test_study_text_table_keeps_whole_refusal_reasons(capsys):
    assert cli.main(["study", "--cases", "stoker", "--operators", "conservative", "classic", "--resolutions", "0.1",
                     "--repeats", "1"]) == 0
    text = capsys.readouterr().out
    with pytest.raises(InputError) as exc:
        warp_sph.simulate("stoker", operators="classic", dx=0.1)
    assert len(str(exc.value)) > 100 and str(exc.value) in text


def test_a_subset_rerun_keeps_the_whole_table_and_device_keys(tmp_path):
    import csv

    from warp_sph.tools import study as S

    out = str(tmp_path / "s")
    full = S.study(["gradient_lattice"], ["classic", "renormalised"], [0.1, 0.05], repeats=1, executor="serial",
                   progress=False, out=out)
    sub = S.study(["gradient_lattice"], ["classic"], [0.1], repeats=1, executor="serial", progress=False, out=out,
                  device=DEVICE)
    assert sub.skipped == 1 and len(sub.rows) == 1  # `--device cpu` (the default's name) finds the default's row
    with open(os.path.join(out, "table.csv")) as fh:
        assert len(list(csv.DictReader(fh))) == 4
    with h5py.File(os.path.join(out, "study.h5")) as f:
        assert f["rows/key"].shape == (4,)
    assert {r["key"] for r in full.rows} >= {r["key"] for r in sub.rows}


# ------------------------------------------------------------------------------------------- packaging


def test_packaging_metadata():
    import tomllib

    with open(os.path.join(ROOT, "pyproject.toml"), "rb") as fh:
        proj = tomllib.load(fh)["project"]
    assert any(c.startswith("License :: OSI Approved :: Apache") for c in proj["classifiers"])
    assert "Programming Language :: Python :: 3.10" in proj["classifiers"]
    assert all(u.startswith("https://") for u in proj.get("urls", {}).values())
    assert "tomli>=1.1; python_version < '3.11'" in proj["dependencies"]
    assert any(d.startswith("meshio") for d in proj["dependencies"])
    text = open(os.path.join(ROOT, "LICENSE")).read()
    assert "Apache License" in text and "Version 2.0, January 2004" in text and "END OF TERMS AND CONDITIONS" in text
    readme = open(os.path.join(ROOT, "README.md")).read()
    setup = readme.split("## Set-up", 1)[1].split("\n## ", 1)[0]
    assert "python3 -m venv" in setup and "CUDA driver" in setup and "minutes" in setup
