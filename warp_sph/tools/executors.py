"""Where a study's rows run: local processes, a Dask cluster, one worker per GPU."""

from __future__ import annotations

import json
import os
import warnings

import warp as wp

from ..base.config import init
from ..base.errors import InputError
from .rows import COLUMNS

#: Retries of a row whose task raised on a Dask worker (a worker that dies is handled by the scheduler: its rows
#: go to another worker, up to distributed.scheduler.allowed-failures times)
DASK_RETRIES = 2


def import_distributed():
    try:
        import distributed
    except ImportError:
        raise InputError('the dask executor needs dask.distributed: pip install "dask[distributed]" '
                         '(or pip install "warp-sph[dask]")') from None
    return distributed


def parse_gpus(gpus):
    """'all', a comma-separated list of CUDA ordinals ('0,2'), a list of ints, or None."""
    if gpus is None:
        return None
    if isinstance(gpus, str):
        if gpus.strip().lower() == "all":
            return "all"
        items = [g.strip() for g in gpus.split(",")]
    else:
        items = list(gpus)
    try:
        out = [int(g) for g in items]
    except (TypeError, ValueError):
        raise InputError(f"gpus must be 'all' or CUDA ordinals such as 0,2, got {gpus!r}") from None
    if not out or any(g < 0 for g in out) or len(set(out)) != len(out):
        raise InputError(f"gpus must be 'all' or distinct CUDA ordinals >= 0 such as 0,2, got {gpus!r}")
    return out


def gpu_workers(gpus, cuda_count: int, visible: str | None = None) -> list[dict]:
    """One worker per GPU: for each worker, its name, the ordinal of its card as this process sees it, and the
    environment that pins it to that card alone (CUDA_VISIBLE_DEVICES = the card's entry in this process's
    CUDA_VISIBLE_DEVICES, `visible`, else its ordinal), so that its rows run on `device` 'cuda:0'.

    gpus: 'all', a list of ordinals or a string '0,2' (see :func:`parse_gpus`); cuda_count: the CUDA devices this
    process sees. No CUDA device: an empty plan (the caller falls back to CPU workers)."""
    sel = parse_gpus(gpus)
    if sel is None or cuda_count <= 0:
        return []
    tokens = [t.strip() for t in visible.split(",")] if visible not in (None, "") else []
    tokens = (tokens + [str(i) for i in range(len(tokens), cuda_count)])[:cuda_count] if tokens else \
        [str(i) for i in range(cuda_count)]
    if sel == "all":
        sel = list(range(cuda_count))
    bad = [g for g in sel if g >= cuda_count]
    if bad:
        raise InputError(f"gpus {', '.join(map(str, bad))}: this machine shows {cuda_count} CUDA device(s) "
                         f"(ordinals 0..{cuda_count - 1}{', CUDA_VISIBLE_DEVICES=' + visible if visible else ''})")
    return [{"name": f"gpu{g}", "ordinal": g, "device": "cuda:0", "env": {"CUDA_VISIBLE_DEVICES": tokens[g]}}
            for g in sel]


def _cuda_count() -> int:
    init("cuda")
    try:
        return int(wp.get_cuda_device_count())
    except Exception:
        return 0


def dask_client(scheduler: str | None = None, workers: int | None = None, gpus=None):
    """A dask.distributed Client: to the scheduler at `scheduler`, else on a LocalCluster of `workers` worker
    processes of one thread each (default: one per core), or of one worker per GPU of `gpus` (each sees its card
    alone). Returns (client, cluster or None, device for the rows or None)."""
    distributed = import_distributed()
    if scheduler:
        if gpus is not None:
            raise InputError("gpus pins the workers of a local cluster; with a scheduler address, start one worker "
                             "per GPU where they run (CUDA_VISIBLE_DEVICES set for each, e.g. `dask cuda worker`) "
                             "and give device cuda")
        try:
            return distributed.Client(scheduler, timeout=30), None, None
        except (OSError, TimeoutError, ValueError) as exc:
            raise InputError(f"cannot reach the Dask scheduler at {scheduler!r}: {exc}") from None
    plan = gpu_workers(gpus, _cuda_count(), os.environ.get("CUDA_VISIBLE_DEVICES")) if gpus is not None else []
    if gpus is not None and not plan:
        warnings.warn("gpus asked for, but no CUDA device is visible: the study runs on CPU workers", stacklevel=3)
    common = dict(processes=True, threads_per_worker=1, dashboard_address=":0")  # any free port
    if plan:
        cluster = distributed.LocalCluster(n_workers=0, **common)
        for w in plan:
            spec = dict(cluster.new_spec)
            spec["options"] = dict(spec["options"], env=dict(w["env"], WARP_SPH_THREADS="1"))
            cluster.worker_spec[w["name"]] = spec
        cluster.scale(len(plan))
        device = "cuda:0"
    else:
        n = int(workers or os.cpu_count() or 1)
        # each worker splits its gather passes over its share of the cores (results do not depend on it)
        threads = os.environ.get("WARP_SPH_THREADS", str(max(1, (os.cpu_count() or 1) // n)))
        cluster = distributed.LocalCluster(n_workers=n, env={"WARP_SPH_THREADS": threads}, **common)
        device = None
    client = distributed.Client(cluster)
    client.wait_for_workers(len(plan) or int(workers or os.cpu_count() or 1), timeout=120)
    return client, cluster, device


def lost_row(cfg: dict, exc: BaseException) -> dict:
    """The row of a task that never returned (its worker died every time it ran it, or the executor failed):
    not written to rows.jsonl, so that a resumed study runs it again."""
    row = {k: cfg.get(k) for k in ("key", "case", "kernel", "dim", "dx", "dtype", "device", "seed", "repeats")}
    row.update(operators=",".join(f"{k}={v}" for k, v in sorted(cfg["operators"].items())),
               pairing=cfg.get("pairing") or "", operator=cfg["operator"],
               params=json.dumps(cfg["params"], sort_keys=True), status="error",
               failure=f"the row did not come back from its worker ({type(exc).__name__}: {exc}); it is not logged, "
                       f"so a resumed study runs it again")
    for c in COLUMNS:
        row.setdefault(c, float("nan") if c not in ("failure", "scheme", "status") else "")
    return row
