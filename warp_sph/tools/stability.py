"""Stability maps: one parameter swept per operator (set) until the run fails — CFL, disorder, resolution contrast,
stiffness, run length, or any case parameter — with the time to failure and the first failing particle and field.
Each value is a small study (:func:`warp_sph.study`) in one folder, so a map resumes like a study (its
rows.jsonl); the map itself is saved as CSV and HDF5 (:func:`save_stability_map`) and read back by
:func:`read_stability_map`.
"""

from __future__ import annotations

import csv
import json
import math
import os

import h5py
import numpy as np

from ..base.errors import InputError
from ..base.smoke import smoke_list
from ..io.atomic import atomic_h5, atomic_path, check_writable, jsonable, study_manifest
from ..run.specs import get_case
from .executors import dask_client
from .rows import refuse_if_all_refused, row_failure
from .study import expand_rows, study

#: Built-in sweeps: parameter, values (ascending = harder), description
SWEEPS = {
    "cfl": ("cfl", [0.25, 0.5, 0.9, 1.0, 1.2, 1.5, 2.0, 3.0], "time step: CFL ramped until failure"),
    "disorder": ("jitter", [0.0, 0.1, 0.2, 0.3, 0.4, 0.45], "initial disorder: jitter as a fraction of dx"),
    "contrast": ("h_variation", [0.0, 0.2, 0.4, 0.6, 0.8], "resolution contrast: per-particle h variation"),
    "long": ("max_steps", [1_000, 10_000, 100_000], "long runs: steps at rest"),
    "stiffness": ("c0", [10.0, 20.0, 50.0, 100.0, 200.0], "stiffness: sound speed / U_max (wcsph cases)"),
    "grading": ("graded", [1.0, 1.5, 2.0, 3.0, 4.0], "resolution contrast: spacing ratio of a graded set"),
}


def stability(case, operators=None, sweep="cfl", values=None, params=None, out=None, executor="serial", workers=None,
              progress=True, resume=True, pairings=None, scheduler=None, gpus=None) -> dict:
    """Sweep one parameter per operator (set) until failure: the stability map (operator x value -> ok / failed).

    operators / pairings as in :func:`~warp_sph.study`. Returns {"case", "sweep", "values", "rows": [...],
    "map": {operators: {"stable_up_to": v, "failed_at": v or None, ...}}}. A failure is detected (non-finite values,
    negative depth, dt collapse), never crashed into; the map keeps the time to failure and the failure record
    (step, time, first failing particle and field). out: a folder for rows.jsonl (resume), the study table and
    stability.csv / stability.h5 (the map). executor: "serial", "dask" (one cluster for the whole map) or any
    executor a study takes."""
    if sweep in SWEEPS:
        param, default_values, _ = SWEEPS[sweep]
    else:
        param, default_values = sweep, None
    values = smoke_list(values if values is not None else (default_values or []))
    if not values:
        raise InputError(f"give values for sweep {sweep!r}; built-in sweeps: {', '.join(SWEEPS)}")
    params = dict(params or {})
    if param == "max_steps":
        params.setdefault("t_end", 1e12)
    operators = [] if operators is None else [operators] if isinstance(operators, (str, dict)) else list(operators)
    pairings = [] if pairings is None else [pairings] if isinstance(pairings, (str, dict)) else list(pairings)
    if not operators and not pairings:
        raise InputError("give operators or pairings for the stability map")
    cspec = get_case(case)
    dx0 = cspec.all_params()["dx"].default
    if out:
        check_writable(os.path.join(out, "rows.jsonl"), creates_folder=True)

    def value_params(v):
        p = dict(params)
        p[param] = v
        return p, float(p.pop("dx", dx0))

    # the whole map refused (an unknown parameter, a sweep the case has no parameter for): stop before running
    refuse_if_all_refused([cfg for v in values for cfg in
                           expand_rows([case], operators, [value_params(v)[1]], ["wendland_c2"], ["float64"], None, 1,
                                   [2], 0, value_params(v)[0], pairings)], "stability map")
    client = cluster = None
    device = None
    if executor == "dask":
        client, cluster, device = dask_client(scheduler, workers, gpus)
    rows = []
    try:
        for v in values:
            p, dx = value_params(v)
            res = study([case], operators, [dx], params=p, out=out, device=device,
                        executor=client if client is not None else executor, workers=workers, progress=progress,
                        resume=resume, repeats=1, refuse_all=False, pairings=pairings)
            for r in res.rows:
                r["sweep"] = param
                r["value"] = v
                rows.append(r)
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    smap = {}
    for r in rows:
        m = smap.setdefault(r["operators"], {"stable_up_to": None, "failed_at": None})
        if r["status"] == "refused":
            m["refused"] = r["failure"]
            continue
        if r["status"] == "ok" and m["failed_at"] is None:
            m["stable_up_to"] = r["value"]
        elif r["status"] != "ok" and m["failed_at"] is None:
            m["failed_at"] = r["value"]
            m["failure"] = row_failure(r)  # the failure record (step, time, particle, field, ...) as an object
            m["time_to_failure"] = r["time_to_failure"]
    result = {"case": case, "sweep": param, "values": values, "rows": rows, "map": smap}
    if out:
        save_stability_map(result, os.path.join(out, "stability"))
    return result


#: The columns of a stability map file: one line per operator (set) and value, with the map of that operator
MAP_COLUMNS = ["case", "sweep", "value", "operators", "pairing", "status", "time_to_failure", "failure_step",
               "failure_time", "failure_particle", "failure_field", "failure_reason", "stable_up_to", "failed_at",
               "refused", "particles", "steps", "wall_time_s", "device_name", "key"]


_TEXT = {"case", "sweep", "operators", "pairing", "status", "failure_field", "failure_reason", "refused",
         "device_name", "key"}


def _num(v):
    return float("nan") if v is None or v == "" else float(v)


def stability_table(result: dict) -> list[dict]:
    """The map as a table: one line per operator (set) and swept value (MAP_COLUMNS)."""
    out = []
    for r in result["rows"]:
        m = result["map"].get(r["operators"], {})
        f = row_failure(r) if r["status"] != "refused" else None
        f = f if isinstance(f, dict) else {}
        out.append({"case": result.get("case", r["case"]), "sweep": result["sweep"], "value": float(r["value"]),
                    "operators": r["operators"], "pairing": r.get("pairing") or "", "status": r["status"],
                    "time_to_failure": _num(r.get("time_to_failure")), "failure_step": _num(f.get("step")),
                    "failure_time": _num(f.get("time")), "failure_particle": _num(f.get("particle")),
                    "failure_field": str(f.get("field") or ""), "failure_reason": str(f.get("reason") or ""),
                    "stable_up_to": _num(m.get("stable_up_to")), "failed_at": _num(m.get("failed_at")),
                    "refused": str(m.get("refused") or ""), "particles": _num(r.get("particles")),
                    "steps": _num(r.get("steps")), "wall_time_s": _num(r.get("wall_time_s")),
                    "device_name": str(r.get("device_name") or ""), "key": str(r["key"])})
    return out


def save_stability_map(result: dict, stem: str) -> tuple[str, str]:
    """Write the map as STEM.csv (MAP_COLUMNS) and STEM.h5 (the same columns, the map per operator set with its
    failure records, the manifest), each under a temporary name, then renamed. Returns both paths."""
    stem = stem[:-4] if stem.endswith((".png", ".csv", ".pdf", ".svg")) else stem[:-3] if stem.endswith(".h5") \
        else stem
    table = stability_table(result)
    csv_path, h5_path = stem + ".csv", stem + ".h5"
    with atomic_path(csv_path) as tmp:
        with open(tmp, "w", newline="") as fh:
            wr = csv.DictWriter(fh, fieldnames=MAP_COLUMNS)
            wr.writeheader()
            for line in table:
                wr.writerow({k: ("" if isinstance(v, float) and math.isnan(v) else v) for k, v in line.items()})
    manifest = study_manifest({"case": result.get("case"), "sweep": result["sweep"], "values": result["values"]})
    with atomic_h5(h5_path) as f:
        f.attrs["layout"] = "warp-sph stability map v1"
        f.attrs["case"] = str(result.get("case") or "")
        f.attrs["sweep"] = result["sweep"]
        f.attrs["values"] = json.dumps(jsonable(result["values"]))
        f.attrs["manifest"] = json.dumps(jsonable(manifest))
        g = f.create_group("rows")
        for c in MAP_COLUMNS:
            vals = [line[c] for line in table]
            g.create_dataset(c, data=np.asarray(vals, dtype=h5py.string_dtype()) if c in _TEXT else
                             np.asarray(vals, dtype=np.float64))
        g = f.create_group("map")
        ops = list(result["map"])
        g.create_dataset("operators", data=np.asarray(ops, dtype=h5py.string_dtype()))
        g.create_dataset("entry", data=np.asarray([json.dumps(jsonable(result["map"][o])) for o in ops],
                                                  dtype=h5py.string_dtype()))
    return csv_path, h5_path


def _map_from_table(table: list[dict]) -> dict:
    smap = {}
    for line in table:
        m = smap.setdefault(line["operators"], {"stable_up_to": None, "failed_at": None})
        if line["refused"]:
            m["refused"] = line["refused"]
            continue
        m["stable_up_to"] = None if math.isnan(line["stable_up_to"]) else line["stable_up_to"]
        if not math.isnan(line["failed_at"]):
            m["failed_at"] = line["failed_at"]
            if line["value"] == line["failed_at"]:
                m["failure"] = {k: line[f"failure_{k}"] for k in ("step", "time", "particle", "field", "reason")}
                for k in ("step", "particle"):
                    if not math.isnan(m["failure"][k]):
                        m["failure"][k] = int(m["failure"][k])
                m["time_to_failure"] = line["time_to_failure"]
    return smap


def read_stability_map(path: str) -> dict:
    """Read a map written by :func:`stability` (``out``: STEM = OUT/stability) or ``warp-sph stability --plot
    PNG`` (STEM = PNG without its suffix), STEM.h5 or STEM.csv: {"case", "sweep", "values",
    "table": [MAP_COLUMNS lines], "map": {operators: {...}}}. From HDF5 the map is the one saved, failure records
    whole; from CSV it is rebuilt from the table (failure records: step, time, particle, field, reason)."""
    if path.endswith(".csv"):
        with open(path, newline="") as fh:
            table = [{k: (v if k in _TEXT else _num(v)) for k, v in line.items()} for line in csv.DictReader(fh)]
        values = list(dict.fromkeys(line["value"] for line in table))
        first = table[0] if table else {}
        return {"case": first.get("case", ""), "sweep": first.get("sweep", ""), "values": values, "table": table,
                "map": _map_from_table(table)}
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("layout") != "warp-sph stability map v1":
                raise InputError(f"{path} is not a warp-sph stability map (layout {f.attrs.get('layout')!r})")
            g = f["rows"]
            cols = {c: [x.decode() if isinstance(x, bytes) else x for x in g[c][()]] if c in _TEXT
                    else [float(x) for x in g[c][()]] for c in MAP_COLUMNS}
            n = len(cols["key"])
            table = [{c: cols[c][i] for c in MAP_COLUMNS} for i in range(n)]
            ops = [x.decode() if isinstance(x, bytes) else x for x in f["map/operators"][()]]
            entries = [json.loads(x.decode() if isinstance(x, bytes) else x) for x in f["map/entry"][()]]
            return {"case": str(f.attrs["case"]), "sweep": str(f.attrs["sweep"]),
                    "values": json.loads(f.attrs["values"]), "table": table, "map": dict(zip(ops, entries)),
                    "manifest": json.loads(f.attrs["manifest"])}
    except OSError as exc:
        raise InputError(f"cannot read stability map {path!r}: {exc}") from None
