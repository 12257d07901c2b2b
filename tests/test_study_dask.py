"""Studies on dask.distributed (issue 16): a LocalCluster of 2 worker processes gives the rows of the serial run,
streams them into rows.jsonl and resumes; a worker killed while it runs a row loses nothing; one worker per GPU
(the mapping from --gpus and CUDA_VISIBLE_DEVICES to the workers' cards, tested without GPUs); the refusals."""

import json
import os
import sys
import tempfile

import pytest

from warp_sph.tools import executors, study as S
import warp_sph
from warp_sph import cli
from warp_sph import InputError

# small rows: one operator-level case and one shallow-water case, two operators, two resolutions
ARGS = (["gradient_jittered", "stoker"], ["conservative", "renormalised_conservative"], [0.1, 0.05])

# where a worker leaves its mark before it dies (inherited by the worker processes, which import this module to
# run _dies_once)
os.environ.setdefault("WARP_SPH_TEST_KILL_DIR", tempfile.mkdtemp(prefix="warp-sph-kill-"))


def _error_columns(rows):
    return [{k: v for k, v in r.items() if k.startswith("error_")} | {"key": r["key"], "status": r["status"]}
            for r in rows]


@pytest.fixture(scope="module")
def serial():
    return warp_sph.study(*ARGS, repeats=1, executor="serial", progress=False)


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1, dashboard_address=":0") as c:
        yield c


def test_local_cluster_of_two_processes_gives_the_serial_rows(serial, tmp_path):
    pytest.importorskip("distributed")
    res = warp_sph.study(*ARGS, repeats=1, executor="dask", workers=2, out=str(tmp_path), progress=False)
    assert _error_columns(res.rows) == _error_columns(serial.rows)
    assert all(c for r in res.rows for c in _error_columns([r])[0] if c.startswith("error_"))
    assert all(r["device_name"].startswith("CPU") for r in res.rows)
    assert res.manifest["config"]["executor"] == "dask"
    # every row streamed into rows.jsonl; an interrupted study resumes without recomputing them
    lines = (tmp_path / "rows.jsonl").read_text().splitlines()
    assert sorted(json.loads(x)["key"] for x in lines) == sorted(r["key"] for r in serial.rows)
    (tmp_path / "rows.jsonl").write_text("\n".join(lines[:5]) + "\n" + lines[5][:30])
    again = warp_sph.study(*ARGS, repeats=1, executor="dask", workers=2, out=str(tmp_path), progress=False)
    assert again.skipped == 5 and _error_columns(again.rows) == _error_columns(serial.rows)


def _dies_once(cfg):
    """Kill the worker process the first time it runs the coarse stoker rows, then run rows as usual."""
    marker = os.path.join(os.environ["WARP_SPH_TEST_KILL_DIR"], cfg["key"])
    if cfg["case"] == "stoker" and cfg["dx"] == 0.1 and not os.path.exists(marker):
        open(marker, "w").close()
        os._exit(17)
    return S.run_row(cfg)


def test_a_killed_worker_s_row_is_run_again(cluster, serial, monkeypatch, tmp_path):
    distributed = pytest.importorskip("distributed")
    monkeypatch.setattr(S, "run_row", _dies_once)
    with distributed.Client(cluster) as client:
        res = warp_sph.study(*ARGS, repeats=1, executor=client, out=str(tmp_path), progress=False)
    killed = [k for k in os.listdir(os.environ["WARP_SPH_TEST_KILL_DIR"])]
    assert len(set(killed) & {r["key"] for r in res.rows if r["case"] == "stoker" and r["dx"] == 0.1}) == 2
    assert [r["status"] for r in res.rows] == ["ok"] * 8
    assert _error_columns(res.rows) == _error_columns(serial.rows)
    assert len((tmp_path / "rows.jsonl").read_text().splitlines()) == 8


def test_cli_dask_scheduler_address(cluster, serial, capsys):
    argv = ["study", "--cases", *ARGS[0], "--operators", *ARGS[1], "--resolutions", "0.1", "0.05", "--repeats",
            "1", "--executor", "dask", "--scheduler", cluster.scheduler_address, "--json", "--no-progress"]
    assert cli.main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert _error_columns(out["rows"]) == _error_columns(serial.rows)
    # --gpus pins the workers of a cluster it starts; with an address the workers are the user's
    assert cli.main(argv + ["--gpus", "all"]) == 2
    assert "one worker per GPU" in capsys.readouterr().err


def test_gpus_without_cuda_fall_back_to_cpu_workers(serial, monkeypatch):
    pytest.importorskip("distributed")
    monkeypatch.setattr(executors, "_cuda_count", lambda: 0)
    with pytest.warns(UserWarning, match="no CUDA device"):
        res = warp_sph.study(ARGS[0][:1], ARGS[1][:1], [0.1], repeats=1, executor="dask", gpus="all", workers=1,
                      progress=False)
    assert res.rows[0]["status"] == "ok" and res.rows[0]["device"] == "cpu"


# -------------------------------------------------------------------------------- one worker per GPU (pure)


def test_one_worker_per_gpu_plan():
    plan = executors.gpu_workers("all", 4)
    assert [w["env"]["CUDA_VISIBLE_DEVICES"] for w in plan] == ["0", "1", "2", "3"]
    assert {w["device"] for w in plan} == {"cuda:0"}  # each worker sees its card alone
    assert len({w["name"] for w in plan}) == 4
    # a list picks ordinals as this process sees them: mapped through its CUDA_VISIBLE_DEVICES
    plan = executors.gpu_workers("0,2", 4, visible="4,5,6,7")
    assert [(w["ordinal"], w["env"]["CUDA_VISIBLE_DEVICES"]) for w in plan] == [(0, "4"), (2, "6")]
    assert [w["env"]["CUDA_VISIBLE_DEVICES"] for w in executors.gpu_workers([1], 2, visible="GPU-aa, GPU-bb")] == ["GPU-bb"]
    assert executors.gpu_workers("all", 2, visible="3,1") == [
        {"name": "gpu0", "ordinal": 0, "device": "cuda:0", "env": {"CUDA_VISIBLE_DEVICES": "3"}},
        {"name": "gpu1", "ordinal": 1, "device": "cuda:0", "env": {"CUDA_VISIBLE_DEVICES": "1"}}]
    assert executors.gpu_workers("all", 0) == [] and executors.gpu_workers("0,1", 0) == []  # no CUDA: CPU workers
    assert executors.gpu_workers(None, 4) == []
    with pytest.raises(InputError, match="shows 2 CUDA device"):
        executors.gpu_workers("0,2", 2)
    for bad in ("0,0", "x", "-1", "", [0, 0]):
        with pytest.raises(InputError, match="gpus must be"):
            executors.parse_gpus(bad)
    assert executors.parse_gpus(" ALL ") == "all" and executors.parse_gpus("2, 0") == [2, 0]


def test_refusals(monkeypatch, capsys):
    with pytest.raises(InputError, match="executor='dask'"):
        warp_sph.study(*ARGS, gpus="all", executor="serial")
    with pytest.raises(InputError, match="device 'cpu'"):
        warp_sph.study(*ARGS, gpus="all", executor="dask", device="cpu")
    monkeypatch.setitem(sys.modules, "distributed", None)  # dask not installed
    with pytest.raises(InputError, match=r'pip install "dask\[distributed\]"'):
        warp_sph.study(*ARGS, executor="dask")
    assert cli.main(["study", "--cases", "stoker", "--operators", "conservative", "--resolutions", "0.1",
                     "--executor", "dask"]) == 2
    assert "pip install" in capsys.readouterr().err
