"""Operator-comparison studies: every chosen operator on the same cases, error against run time, and
stability maps on stiff and extreme cases.

A study is a list of rows, one per run: (case, operators, kernel, dtype, resolution, repeat set-up).
Rows run through any ``concurrent.futures.Executor`` (a local process pool by default, "serial" to run
in this process, which gives the cleanest timings), are appended to ``rows.jsonl`` as they finish (an
interrupted study resumes without recomputing them) and end up as a tidy table saved to CSV and HDF5
with a manifest (library and Warp versions, device, seeds, full configuration).

Every row goes through :func:`warp_sph.simulate`: scheme cases, and the operator-level cases of the `gradient`
pseudo-scheme (gradient_lattice, gradient_jittered, gradient_graded, gradient_truncated: a smooth field's gradient
through one operator on a verification set; `dims` applies to them). Timing (``wall_time_s``): the timed part of a
run — its steps, or one operator evaluation — as the median over the repeats, with the device synchronised before
the clock is read; compilation and set-up are reported apart (``warmup_s``, ``compile_time_s``).
"""

from __future__ import annotations

import concurrent.futures
import csv
import json
import math
import multiprocessing
import os
import sys
import time
from dataclasses import dataclass, field

import h5py
import numpy as np

from ..base.config import resolve_device, resolve_dtype
from ..base.errors import InputError, unknown_name
from ..base.smoke import smoke_list, smoke_steps
from ..io.atomic import atomic_h5, atomic_path, check_writable, jsonable, study_manifest, write_text_atomic
from ..kernels import get_kernel
from ..run.progress import format_seconds
from ..run.simulate import as_slots, coerce_params
from ..run.specs import case_names, get_case, get_scheme
from .analysis import convergence_orders, cost_at_accuracy, pareto_front
from .executors import DASK_RETRIES, dask_client, import_distributed, lost_row, parse_gpus
from .pairings import check_pairing_names, pairing_label, pairing_slots, parse_pairing
from .plot import plot_study
from .rows import COLUMNS, has_dim, refuse_if_all_refused, row_key, run_row, run_rows_together


@dataclass
class StudyResult:
    """What :func:`study` returns: the table of runs and what is read off it.

    Attributes:
        rows: one dict per run (case, operators, resolution, kernel, dtype, repeat: errors, measures, wall time,
            particles, status, device).
        manifest: versions, device, the study's arguments (also written as manifest.json with `out`).
        out: the folder the table was written to, or None.
        skipped: rows found finished on resume (not run again).
        columns: the table's columns in order.
        target_error: the error at which cost at equal accuracy is read: a number, {case: number}, or None
            (the finest error every operator reaches, per case).
    """

    rows: list
    manifest: dict
    out: str | None = None
    skipped: int = 0  # rows found finished on resume
    columns: list = field(default_factory=list)
    target_error: object = None  # cost at accuracy: a number, {case: number}, or None (the default per case)

    def error_columns(self) -> list[str]:
        """The names of the error columns of the table (``error_*``), sorted."""
        return sorted({k for r in self.rows for k in r if k.startswith("error_")})

    def table(self) -> list[dict]:
        """The rows: one dict per case, operator (set), resolution, kernel, dtype and repeat."""
        return self.rows

    def orders(self, error: str | None = None) -> list[dict]:
        """Observed convergence order per (case, operators, kernel, dtype, dim), fitted over resolutions."""
        return convergence_orders(self.rows, error)

    def pareto(self, error: str | None = None) -> list[dict]:
        """The rows on the Pareto front of `error` (default: each case's primary error) against wall time."""
        return pareto_front(self.rows, error)

    def cost_at_accuracy(self, error: str | None = None, target=None) -> list[dict]:
        """Wall time and particles to reach error `target` (default: the study's target_error, else the finest
        error every operator reaches), per case and operator (set), interpolated in log-log between the two runs that
        bracket it, never extrapolated."""
        return cost_at_accuracy(self.rows, error, self.target_error if target is None else target)

    def plot(self, path: str, error: str | None = None, target=None) -> str:
        """Draw the study's figure into `path` (needs matplotlib): error against resolution and against wall
        time per case, one curve per operator (set), the cost to reach `target` marked; returns the path."""
        return plot_study(self.rows, path, error, self.target_error if target is None else target)


def save_table(rows, out: str, manifest: dict) -> None:
    """CSV and HDF5 copies of the table, and the manifest (each written under a temporary name, then renamed)."""
    cols = COLUMNS + sorted({k for r in rows for k in r if k.startswith(("error_", "measure_"))})
    with atomic_path(os.path.join(out, "table.csv")) as tmp:
        with open(tmp, "w", newline="") as fh:
            wr = csv.DictWriter(fh, fieldnames=cols, extrasaction="ignore")
            wr.writeheader()
            for r in rows:
                wr.writerow(r)
    with atomic_h5(os.path.join(out, "study.h5")) as f:
        f.attrs["layout"] = "warp-sph study table v1"
        f.attrs["manifest"] = json.dumps(jsonable(manifest))
        g = f.create_group("rows")
        for c in cols:
            vals = [r.get(c, float("nan")) for r in rows]
            if all(isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) for v in vals):
                g.create_dataset(c, data=np.asarray(vals, dtype=np.float64))
            else:
                g.create_dataset(c, data=np.asarray([str(v) for v in vals], dtype=h5py.string_dtype()))
    write_text_atomic(os.path.join(out, "manifest.json"), json.dumps(jsonable(manifest), indent=1))


def _normalised_params(case: str, params: dict) -> dict:
    """The row parameters as the run will see them (typed), so that `--set cfl=0.5` and a config file's
    cfl = 0.5 give the same row key; left as given where the case refuses them (the row is then refused)."""
    cspec = get_case(case)
    try:
        return coerce_params(cspec, get_scheme(cspec.scheme), dict(params or {}))
    except InputError:
        return dict(params or {})


def expand_rows(cases, operators, resolutions, kernels, dtypes, device, repeats, dims, seed, params,
            pairings=()) -> list[dict]:
    parsed = [parse_pairing(p) for p in pairings or ()]
    rows = []
    for case in cases:
        scheme = get_scheme(get_case(case).scheme)
        primary = scheme.primary() if scheme.slots else ""
        row_params = _normalised_params(case, params)
        choices = []  # (slots, label, refusal)
        for ops in operators or ():
            ops_d = as_slots(scheme, ops)
            check_pairing_names(scheme, ops_d)
            choices.append((ops_d, pairing_label(scheme, ops_d), None))
        for given, pr in zip(pairings or (), parsed):
            ops_d, why = pairing_slots(scheme, pr)
            check_pairing_names(scheme, ops_d)
            label = pairing_label(scheme, ops_d) if not why else (given if isinstance(given, str) else
                                                                   ",".join(f"{k}={v}" for k, v in pr.items()))
            choices.append((ops_d, label, why))
        for ops_d, label, why in choices:
            for kernel in kernels:
                for dtype in dtypes:
                    for dim in (dims if has_dim(case) else [1]):
                        for dx in resolutions:
                            cfg = {"case": case, "operators": ops_d, "operator": ops_d.get(primary, ""),
                                   "kernel": kernel, "dtype": dtype, "device": device, "dx": float(dx), "dim": dim,
                                   "repeats": int(repeats), "seed": int(seed), "params": dict(row_params)}
                            if why:
                                cfg["refused"] = why
                                cfg["pairing"] = label
                            cfg["key"] = row_key(cfg)
                            cfg["pairing"] = label  # not in the key: the same operators give the same row
                            rows.append(cfg)
    # the same row asked twice (an operator and a pairing naming the same slots) runs once
    return list({c["key"]: c for c in rows}.values())


def _validate_cases(cases):
    valid = case_names()
    for c in cases:
        if c not in valid:
            raise unknown_name("study case", c, valid)


def study(cases, operators=None, resolutions=None, kernels=("wendland_c2",), dtypes=("float64",), device=None,
          repeats=3, dims=(2,), seed=0, params=None, out=None, executor=None, workers=None, progress=True,
          resume=True, refuse_all: bool = True, pairings=None, target_error=None, scheduler=None,
          gpus=None) -> StudyResult:
    """Run every operator (set) on every case at every resolution, kernel and dtype.

    cases: operator-level (gradient_lattice, gradient_jittered, gradient_graded, gradient_truncated; `dims`
    applies) and scheme-level case names. operators: names (for the scheme's primary slot) or {slot: name} dicts.
    pairings: operator sets whose slots vary together: 'a/b' (the scheme's slots in their declared order, wcsph:
    divergence/pressure_gradient), 'slot=name,slot=name' or dicts; one that does not fit a case's scheme, or that
    the scheme refuses, is a refused row with the reason. resolutions: dx values. out: a folder for rows.jsonl,
    table.csv, study.h5, manifest.json (resumable). target_error: the error at which cost at equal accuracy is
    read (a number, {case: number}, default the finest error every operator reaches; see
    :meth:`StudyResult.cost_at_accuracy`). executor: "serial" (this process: the cleanest timings), "together" (this
    process, every run at once on the device: warp_sph.simulate_together; the same errors, no timings), "processes" (a
    local pool of `workers` processes), "dask" (dask.distributed: the scheduler at `scheduler`, else a LocalCluster
    of `workers` processes, or one worker per GPU of `gpus`: 'all' or ordinals), a dask Client, or any
    concurrent.futures Executor; None (the default): serial, or processes where workers > 1. A process pool
    re-imports the calling script in each worker (spawn), so a script that calls study() with one needs the
    `if __name__ == "__main__":` guard."""
    cases = [cases] if isinstance(cases, str) else list(cases)
    operators = [] if operators is None else [operators] if isinstance(operators, (str, dict)) else list(operators)
    pairings = [] if pairings is None else [pairings] if isinstance(pairings, (str, dict)) else list(pairings)
    _validate_cases(cases)
    if not operators and not pairings:
        raise InputError("give operators (one slot each) or pairings (slots varied together), or both")
    if not resolutions:
        raise InputError("give at least one resolution (dx)")
    for dx in resolutions:
        if isinstance(dx, bool) or not isinstance(dx, (int, float)) or not (math.isfinite(dx) and dx > 0):
            raise InputError(f"resolutions must be particle spacings dx > 0, got {dx!r}")
    if isinstance(repeats, bool) or not isinstance(repeats, int) or repeats < 1:
        raise InputError(f"repeats must be an integer >= 1, got {repeats!r}")
    if smoke_steps():  # WARP_SPH_SMOKE: the first two resolutions, one repeat
        resolutions, repeats = smoke_list(resolutions), 1
    for t in (target_error.values() if isinstance(target_error, dict) else [target_error]):
        if t is not None and (isinstance(t, bool) or not isinstance(t, (int, float)) or not (math.isfinite(t) and
                                                                                            t > 0)):
            raise InputError(f"target_error must be an error > 0, got {t!r}")
    if isinstance(target_error, dict):
        _validate_cases(target_error)
    for dt in dtypes:
        resolve_dtype(dt)
    for k in kernels:
        get_kernel(k)
    if executor is None:
        executor = "processes" if workers is not None and int(workers) > 1 else "serial"
    if isinstance(executor, str) and executor not in ("serial", "processes", "dask", "together"):
        raise InputError(f"executor must be 'serial', 'together', 'processes', 'dask', a dask Client or a "
                         f"concurrent.futures Executor, got {executor!r}")
    _refuse_pool_in_a_worker(executor)
    dask_kind = executor == "dask" or type(executor).__module__.startswith("distributed")
    if (gpus is not None or scheduler) and not dask_kind:
        raise InputError("gpus and scheduler are options of the dask executor: add executor='dask' "
                         "(--executor dask)")
    if gpus is not None:
        parse_gpus(gpus)
        if device is not None and not str(device).startswith("cuda"):
            raise InputError(f"gpus runs the rows on CUDA devices, but device {device!r} was asked for; drop one")
    if executor == "dask":
        import_distributed()  # refused before anything runs when dask is not installed
    if out:
        check_writable(os.path.join(out, "rows.jsonl"), creates_folder=True)
    client = cluster = None
    if executor == "dask":
        client, cluster, dask_device = dask_client(scheduler, workers, gpus)
        device = dask_device or device
    try:
        return _study(cases, operators, resolutions, kernels, dtypes, device, repeats, dims, seed, params, out,
                      executor if client is None else client, workers, progress, resume, refuse_all, pairings,
                      target_error, dict(executor="dask" if dask_kind else executor if isinstance(executor, str)
                                         else type(executor).__name__, scheduler=scheduler, gpus=gpus))
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()


def _resumed_rows(out: str | None, resume: bool) -> dict:
    """The finished rows of a study folder's rows.jsonl (key -> row), its log rewritten with the intact ones."""
    done = {}
    if not out:
        return done
    os.makedirs(out, exist_ok=True)
    path = os.path.join(out, "rows.jsonl")
    if resume and os.path.exists(path):
        with open(path) as fh:
            for line in fh:
                line = line.strip()
                if line:
                    try:
                        r = json.loads(line)
                    except json.JSONDecodeError:
                        continue  # a line cut by an interruption
                    done[r["key"]] = r
        # rewrite the log with the intact rows only, so that appends start on a clean line
        tmp = path + ".tmp"
        with open(tmp, "w") as fh:
            for r in done.values():
                fh.write(json.dumps(r, default=float) + "\n")
        os.replace(tmp, path)
    return done


def _progress_line(row: dict, k: int, total: int, elapsed: float, executor) -> str:
    prim = f"error_{get_case(row['case']).primary_error}"
    err = next((f"{c[6:]}={row[c]:.3g}" for c in [prim] + sorted(row) if c.startswith("error_")
                and isinstance(row.get(c), float) and math.isfinite(row[c])), "")
    eta = elapsed * (total - k) / k if k else float("nan")
    where = f" on {row['device_name']}" if row.get("device_name") and executor not in ("serial", None) else ""
    return (f"[study {k}/{total}, {100 * k / total:.0f} %, elapsed {format_seconds(elapsed)}, ETA "
            f"{format_seconds(eta)}] {row['case']} {row['pairing'] or row['operators']} {row['kernel']} "
            f"{row['dtype']} dx={row['dx']:g}: {row['status']} {err} {row['wall_time_s']:.3g} s{where}\n")


def _refuse_pool_in_a_worker(executor) -> None:
    """A study with a process pool called while a pool's worker imports the calling script (a script without the
    __main__ guard): refused with the fix, instead of every row failing."""
    if executor == "processes" and multiprocessing.parent_process() is not None and \
            getattr(sys.modules.get("__main__"), "__name__", "") == "__mp_main__":
        raise InputError("warp_sph.study(executor='processes') runs its rows in worker processes that import the "
                         "calling script again, and this script calls study() when imported: put the call under "
                         "`if __name__ == \"__main__\":` (or use executor='serial', the default)")


def _run_rows(todo: list, executor, workers, finished) -> None:
    """Run the rows in this process (serial), on a local process pool ("processes"), a Dask client or any
    concurrent.futures executor, calling ``finished(row, k, total, log)`` as each one ends."""
    total = len(todo)
    if executor == "together":  # every row's runs at once on the device (rows.run_rows_together)
        for k, row in enumerate(run_rows_together(todo), 1):
            finished(row, k, total)
        return
    if executor == "serial" or (total <= 1 and executor == "processes"):
        for k, cfg in enumerate(todo, 1):
            finished(run_row(cfg), k, total)
        return
    if not total:
        return
    own = executor == "processes"
    if type(executor).__module__.startswith("distributed"):  # a dask Client: rows as independent tasks
        ex = executor.get_executor(retries=DASK_RETRIES, pure=False)
    elif own:
        # spawn, not fork: the children start their own Warp runtime (kernels come from the shared cache)
        ex = concurrent.futures.ProcessPoolExecutor(max_workers=workers or min(os.cpu_count() or 1, total),
                                                    mp_context=multiprocessing.get_context("spawn"))
    else:
        ex = executor
    try:
        futs = {ex.submit(run_row, cfg): cfg for cfg in todo}
        for k, fut in enumerate(concurrent.futures.as_completed(futs), 1):
            try:
                row, log = fut.result(), True
            except (InputError, KeyboardInterrupt):
                raise
            except concurrent.futures.process.BrokenProcessPool as exc:
                if own and k == 1:  # the pool died before any row finished: the workers could not start
                    raise InputError("the study's worker processes died before finishing a row (BrokenProcessPool): "
                                     "a script that calls warp_sph.study(executor='processes') needs the call under "
                                     "`if __name__ == \"__main__\":` (the workers import the script again), or "
                                     "use executor='serial', the default") from exc
                row, log = lost_row(futs[fut], exc), False
            except Exception as exc:  # a worker lost for good, a broken pool: this row only
                row, log = lost_row(futs[fut], exc), False
            finished(row, k, total, log)
    finally:
        if own:
            ex.shutdown(cancel_futures=True)
        elif ex is not executor:
            ex.shutdown(wait=False)


def _study(cases, operators, resolutions, kernels, dtypes, device, repeats, dims, seed, params, out, executor,
           workers, progress, resume, refuse_all, pairings, target_error, run_config) -> StudyResult:
    device = resolve_device(device)  # the default device named, so that its rows share keys with --device cpu
    configs = expand_rows(cases, operators, resolutions, kernels, dtypes, device, repeats, dims, seed, params, pairings)
    config = {"cases": cases, "operators": operators, "pairings": pairings, "resolutions": list(resolutions),
              "kernels": list(kernels), "dtypes": list(dtypes), "device": device, "repeats": repeats,
              "dims": list(dims), "seed": seed, "params": params or {}, "target_error": target_error, **run_config}
    manifest = study_manifest(config)
    done = _resumed_rows(out, resume)
    todo = [c for c in configs if c["key"] not in done]
    if refuse_all:
        refuse_if_all_refused(todo)
    rows = {k: v for k, v in done.items() if k in {c["key"] for c in configs}}
    skipped = len(rows)
    logged = dict(done)  # every row of rows.jsonl: the saved table is the whole folder's, not this call's
    t_start = time.perf_counter()

    def finished(row, k, total, log=True):
        rows[row["key"]] = row
        if out and log:
            logged[row["key"]] = row
            with open(os.path.join(out, "rows.jsonl"), "a") as fh:
                fh.write(json.dumps(row, default=float) + "\n")
        if progress:
            sys.stderr.write(_progress_line(row, k, total, time.perf_counter() - t_start, executor))
            sys.stderr.flush()

    _run_rows(todo, executor, workers, finished)
    ordered = [rows[c["key"]] for c in configs if c["key"] in rows]
    if out:
        manifest["rows_in_table"] = len(logged)
        save_table(list(logged.values()), out, manifest)
    return StudyResult(ordered, manifest, out, skipped, target_error=target_error)
