"""What a new user hits first (issue 40): a restart after an output interval, files of another run that must not be
replaced silently, missing folders, the study API's default executor, the output-interval guard, and a jitter that
every case applies or refuses."""

import subprocess
import sys
import textwrap

import numpy as np
import pytest

import warp_sph
from warp_sph import InputError, cli

from conftest import DEVICE


def test_a_restart_after_an_output_interval_continues(tmp_path):
    # t_end = 0.3 = 3 * 0.1 in decimal, but 3 * 0.1 = 0.30000000000000004 in binary: the checkpoint's pending output
    # time lies an ulp past t, and a restart used to take a step of 5.6e-17 there ("time step collapsed")
    ck = tmp_path / "ck.h5"
    first = warp_sph.simulate("dam_break", dx=0.1, t_end=0.3, output_interval=0.1, checkpoint=str(ck), device=DEVICE)
    assert first.status == "ok" and first.time == pytest.approx(0.3)
    rest = warp_sph.simulate("dam_break", restart=str(ck), t_end=0.5, output=str(tmp_path / "rest.h5"))
    assert rest.status == "ok" and rest.time == pytest.approx(0.5)
    assert rest.steps > first.steps + 100  # a real continuation, not a stalled clock
    times = [t for t, _, _ in warp_sph.read_result(str(tmp_path / "rest.h5")).snapshots]
    assert times == pytest.approx([0.4, 0.5])  # the next grid times, none an ulp after the restart


def test_an_output_of_another_run_is_not_replaced_silently(tmp_path, capsys):
    out = tmp_path / "run.h5"
    warp_sph.simulate("stoker", dx=0.2, output=str(out))
    before = out.read_bytes()
    with pytest.raises(InputError, match=r"run\.h5 exists: a file of another run .* pass --overwrite"):
        warp_sph.simulate("stoker", dx=0.2, output=str(out))
    assert out.read_bytes() == before
    assert cli.main(["run", "stoker", "--dx", "0.2", "--output", str(out)]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert cli.main(["run", "stoker", "--dx", "0.2", "--output", str(out), "--overwrite"]) == 0
    assert out.read_bytes() != before
    # a file that is not a run file is not replaced either
    other = tmp_path / "notes.h5"
    other.write_text("mine")
    with pytest.raises(InputError, match="not a warp-sph run or checkpoint"):
        warp_sph.simulate("stoker", dx=0.2, checkpoint=str(other))
    assert other.read_text() == "mine"


def test_a_restart_writes_into_its_own_run_and_refuses_another_runs_file(tmp_path):
    a, b, ck = tmp_path / "a.h5", tmp_path / "b.h5", tmp_path / "ck.h5"
    warp_sph.simulate("stoker", dx=0.2, t_end=0.3, output=str(a), output_interval=0.1, checkpoint=str(ck))
    warp_sph.simulate("stoker", dx=0.2, t_end=0.3, output=str(b))
    b_before = b.read_bytes()
    with pytest.raises(InputError, match="b.h5 exists: a file of another run"):
        warp_sph.simulate("stoker", restart=str(ck), t_end=0.6, output=str(b))
    assert b.read_bytes() == b_before
    # the checkpointed run's own file and checkpoint: continued, as documented
    r = warp_sph.simulate("stoker", restart=str(ck), t_end=0.6, output=str(a), checkpoint=str(ck))
    assert r.status == "ok" and r.time == pytest.approx(0.6)


def test_a_missing_folder_is_refused_with_the_fix(tmp_path, capsys):
    missing = tmp_path / "no" / "such"
    with pytest.raises(InputError, match=r"the folder .*no/such does not exist; create it first \(mkdir -p"):
        warp_sph.simulate("stoker", dx=0.2, output=str(missing / "x.h5"))
    assert not (tmp_path / "no").exists()
    assert cli.main(["study", "--cases", "gradient_lattice", "--operators", "classic", "--resolutions", "0.125",
                     "--plot", str(missing / "p.png")]) == 2
    assert "does not exist" in capsys.readouterr().err
    # a study's --out folder is the one it makes: its parent must exist, the folder itself need not
    res = warp_sph.study(["gradient_lattice"], ["classic"], [0.125], repeats=1, progress=False, out=str(tmp_path / "st"))
    assert res.rows and (tmp_path / "st" / "table.csv").exists()


def test_the_study_api_runs_serially_by_default_and_a_pool_without_a_main_guard_says_why(tmp_path):
    res = warp_sph.study(["gradient_lattice"], ["classic", "renormalised"], [0.125], repeats=1, progress=False)
    assert res.manifest["config"]["executor"] == "serial" and all(r["status"] == "ok" for r in res.rows)
    script = tmp_path / "no_guard.py"
    script.write_text(textwrap.dedent("""
        import warp_sph
        warp_sph.study(["gradient_lattice"], ["classic", "renormalised"], [0.125, 0.0625], repeats=1,
                       progress=False, executor="processes", workers=2)
    """))
    proc = subprocess.run([sys.executable, "-W", "ignore", str(script)], capture_output=True, text=True,
                          timeout=600, cwd=str(tmp_path))
    assert proc.returncode != 0 and 'if __name__ == "__main__":' in proc.stderr


def test_a_large_output_volume_is_warned_about(tmp_path):
    with pytest.warns(UserWarning, match=r"output_interval 0\.001 asks for 1500 snapshots .*hit exactly"):
        warp_sph.simulate("stoker", dx=0.2, output=str(tmp_path / "o.h5"), output_interval=1e-3, max_steps=5)


@pytest.mark.parametrize("case, kw", [("hydrostatic", dict(dx=0.1)), ("dam_break", dict(dx=0.1)),
                                      ("poiseuille", dict(dx=0.05)), ("couette", dict(dx=0.05)),
                                      ("taylor_green", dict(dx=0.1)), ("hydrostatic_3d", dict(dx=0.1, w=0.6)),
                                      ("dam_break_3d", dict(dx=0.125, w=0.75, tank=3.0)), ("stoker", dict(dx=0.1))])
def test_jitter_moves_the_fluid_of_every_case(case, kw):
    # the fluid's positions move by up to jitter dx (walls stay regular); no case accepts a jitter and ignores it
    a = warp_sph.build_solver(case, jitter=0.0, device=DEVICE, **kw).fields()["x"]
    b = warp_sph.build_solver(case, jitter=0.3, device=DEVICE, **kw).fields()["x"]
    moved = np.abs(np.asarray(a) - np.asarray(b)).max() / kw["dx"]
    assert 0.1 < moved <= 0.3 + 1e-9, moved


def test_jitter_is_refused_where_the_set_fixes_the_disorder():
    with pytest.raises(InputError, match="operator-level cases evaluate on the fixed verification sets"):
        warp_sph.simulate("gradient_lattice", jitter=0.2)
