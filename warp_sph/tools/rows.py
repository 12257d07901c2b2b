"""One row of a study: a run (or its refusal, or its failure) as a flat record of the study table."""

from __future__ import annotations

import hashlib
import json
import os
import platform
import warnings

import numpy as np
import warp as wp

from ..base.errors import ConvergenceError, InputError
from ..run.ensemble import simulate_together
from ..run.monitors import suspect_summary
from ..run.simulate import check_run, simulate
from ..run.specs import get_case, get_scheme

#: Columns every row has (errors come as error_<name> columns besides these)
COLUMNS = ["key", "case", "scheme", "operators", "pairing", "operator", "kernel", "dim", "particles", "dx", "h_dx",
           "dtype", "device", "device_name", "wall_time_s", "warmup_s", "compile_time_s", "steps",
           "particle_steps_per_s", "pairs", "status", "failure", "time_to_failure", "seed", "repeats", "params"]


def row_key(cfg: dict) -> str:
    return hashlib.sha1(json.dumps(cfg, sort_keys=True, default=str).encode()).hexdigest()[:16]


def has_dim(case: str) -> bool:
    """Whether a case takes the study's `dims` axis (its scheme has a `dim` parameter)."""
    return "dim" in get_scheme(get_case(case).scheme).all_params()


def _row_params(cfg: dict) -> dict:
    """The keyword arguments of simulate() for one row."""
    params = dict(cfg["params"])
    params.update(dx=cfg["dx"], dtype=cfg["dtype"], device=cfg["device"], seed=cfg["seed"])
    if has_dim(cfg["case"]):
        params["dim"] = cfg["dim"]
    if "kernel" not in params and cfg["kernel"]:
        params["kernel"] = cfg["kernel"]
    return params


def row_refusal(cfg: dict) -> str | None:
    """Why a row would be refused (bad input, found without building or running anything), or None."""
    if cfg.get("refused"):
        return cfg["refused"]
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            check_run(cfg["case"], operators=cfg["operators"], **_row_params(cfg))
    except InputError as exc:
        return str(exc)
    return None


def refuse_if_all_refused(configs: list, what: str = "study") -> None:
    """Stop (InputError, exit code 2) before running when every row would be refused: the reasons, each once."""
    if not configs:
        return
    reasons = [row_refusal(c) for c in configs]
    if all(reasons):
        distinct = list(dict.fromkeys(reasons))
        raise InputError(f"every row of this {what} would be refused, so nothing was run: " + "; ".join(distinct))


def row_failure(row: dict):
    """A row's failure as an object: the failure record of a failed run (a dict), the reason of a refused row
    or the accuracy monitors' breaks of a suspect one (a string), or None."""
    f = row.get("failure")
    if not f:
        return None
    if isinstance(f, str) and f.startswith("{"):
        try:
            return json.loads(f)
        except json.JSONDecodeError:
            return f
    return f


def row_as_json(row: dict) -> dict:
    """A table row with its nested columns (failure, params) as objects."""
    out = dict(row)
    out["failure"] = row_failure(row)
    if isinstance(row.get("params"), str):
        try:
            out["params"] = json.loads(row["params"])
        except json.JSONDecodeError:
            pass
    return out


def device_name(device) -> str:
    """The name of the card (or CPU) a Warp device alias stands for, e.g. 'NVIDIA H100 80GB HBM3' for 'cuda:0'."""
    try:
        dev = wp.get_device(device or None)
    except Exception:  # an alias this process cannot resolve: the row keeps its alias in `device`
        return ""
    if dev.is_cpu:
        return f"CPU ({_cpu_model()}, {os.cpu_count()} cores)"
    return str(dev.name)


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _scheme_row(cfg: dict) -> dict:
    params = _row_params(cfg)
    try:
        runs = [simulate(cfg["case"], operators=cfg["operators"], **params)
                for _ in range(max(1, int(cfg["repeats"])))]
    except InputError as exc:
        return dict(status="refused", failure=str(exc), errors={})
    except ConvergenceError as exc:  # a solve at set-up that cannot converge: this row failed, the study goes on
        return dict(status="failed", failure=json.dumps({"step": 0, "time": 0.0, "particle": -1, "field": "row_sum",
                                                         "value": None, "reason": str(exc)}),
                    time_to_failure=0.0, errors={})
    return _row_of(runs)


def _row_of(runs) -> dict:
    """A scheme row's columns from its repeats' RunResults."""
    r = runs[0]
    return dict(scheme=r.scheme, particles=r.particles, h_dx=float(r.params.get("h_factor", float("nan"))),
                dim=int(r.summary.get("dim", 1)),
                wall_time_s=float(np.median([x.run_time_s for x in runs])), warmup_s=float(r.compile_time_s),
                compile_time_s=float(r.compile_time_s), steps=r.steps,
                particle_steps_per_s=float(np.median([x.particle_steps_per_s for x in runs])),
                pairs=int(r.summary.get("pairs", -1)) * max(r.steps, 1) if r.summary.get("pairs", -1) >= 0 else -1,
                status=r.status, failure=json.dumps(r.failure) if r.failure else _suspect_text(runs),
                time_to_failure=float(r.failure["time"]) if r.failure else float("nan"), errors=dict(r.errors),
                measures=dict(r.measures), device=str(r.params.get("device") or ""))


def _suspect_text(runs) -> str:
    """The failure column of a suspect row: why (every repeat's breaks, once each), or ""."""
    breaks = {b["monitor"]: b for r in runs for b in r.suspect}
    return f"suspect: {suspect_summary(list(breaks.values()))}" if breaks else ""


def run_rows_together(cfgs: list) -> list:
    """Run study rows at once on their device (the study's executor "together": warp_sph.simulate_together, each
    run on a stream of its own): the scheme rows' runs (every repeat) together, refused and operator-level rows
    as run_row does. Their timing columns are NaN: runs sharing the device have no cost of their own (a study that
    compares cost runs serially); errors, status and steps are the serial runs' to the bit."""
    out, batch = [None] * len(cfgs), []
    for k, cfg in enumerate(cfgs):
        if row_refusal(cfg) is not None or not get_scheme(get_case(cfg["case"]).scheme).time_stepped:
            out[k] = run_row(cfg)
            continue
        batch += [(k, dict(case=cfg["case"], operators=cfg["operators"], **_row_params(cfg)))
                  for _ in range(max(1, int(cfg["repeats"])))]
    try:
        results = simulate_together([a for _, a in batch]) if batch else []
    except (ConvergenceError, InputError):  # one run's set-up failed: each row on its own (run_row refuses or
        # fails that one, as a serial study does)
        for k in {k for k, _ in batch}:
            out[k] = run_row(cfgs[k])
        return out
    by_row = {}
    for (k, _), res in zip(batch, results):
        by_row.setdefault(k, []).append(res)
    for k, runs in by_row.items():
        res = _row_of(runs)
        res.update(wall_time_s=float("nan"), particle_steps_per_s=float("nan"))
        out[k] = _assemble(cfgs[k], res)
    return out


def run_row(cfg: dict) -> dict:
    """Run one study row (a top-level function, so process pools can pickle it)."""
    if cfg.get("refused"):
        res = dict(status="refused", failure=cfg["refused"], errors={})
    else:
        try:
            res = _scheme_row(cfg)
        except InputError as exc:
            res = dict(status="refused", failure=str(exc), errors={})
    return _assemble(cfg, res)


def _assemble(cfg: dict, res: dict) -> dict:
    """A table row: the row's configuration columns and what its runs gave."""
    row = {k: cfg.get(k) for k in ("key", "case", "kernel", "dim", "dx", "dtype", "device", "seed", "repeats")}
    row["operators"] = ",".join(f"{k}={v}" for k, v in sorted(cfg["operators"].items()))
    row["pairing"] = cfg.get("pairing") or ""
    row["operator"] = cfg["operator"]
    row["params"] = json.dumps(cfg["params"], sort_keys=True)
    row["device_name"] = device_name(row.get("device")) if res.get("status") != "refused" else ""
    errors = res.pop("errors", {})
    measures = res.pop("measures", {})
    row.update(res)
    for k, v in errors.items():
        row[f"error_{k}"] = float(v)
    for k, v in measures.items():
        row[f"measure_{k}"] = float(v)
    for c in COLUMNS:
        row.setdefault(c, float("nan") if c not in ("failure", "scheme", "status") else "")
    return row
