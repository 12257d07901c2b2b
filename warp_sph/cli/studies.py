"""`warp-sph study` and `warp-sph stability`."""

from __future__ import annotations

import argparse
import math

import numpy as np

from ..base.errors import InputError
from ..io.atomic import check_writable
from ..tools.plot import plot_stability
from ..tools.rows import row_as_json
from ..tools.stability import SWEEPS, save_stability_map, stability
from ..tools.study import study
from .common import fmt, load_toml, parse_sets, print_json, progress_default


def _study_inputs(args) -> dict:
    cfg = load_toml(args.config) if args.config else {}
    known = {"cases", "operators", "pairings", "resolutions", "kernels", "dtypes", "device", "repeats", "dims", "seed",
             "params", "out", "workers", "target_error", "executor", "scheduler", "gpus"}
    unknown = set(cfg) - known
    if unknown:
        raise InputError(f"unknown key(s) in {args.config}: {', '.join(sorted(unknown))}; known: "
                         f"{', '.join(sorted(known))}")
    for k in ("cases", "operators", "pairings", "resolutions", "kernels", "dtypes", "dims"):
        v = getattr(args, k, None)
        if v:
            cfg[k] = v
    for k in ("device", "repeats", "seed", "out", "workers", "executor", "scheduler", "gpus"):
        v = getattr(args, k, None)
        if v is not None:
            cfg[k] = v
    if args.target_error:
        cfg["target_error"] = _parse_targets(args.target_error)
    params = dict(cfg.get("params", {}))
    params.update(parse_sets(args.set))
    cfg["params"] = params
    if not cfg.get("cases"):
        raise InputError("a study needs cases (--cases or the config file)")
    if not cfg.get("operators") and not cfg.get("pairings"):
        raise InputError("a study needs operators or pairings (--operators, --pairings or the config file)")
    return cfg


def _parse_targets(items):
    """--target-error EPS (every case) or CASE=EPS ... (per case)."""
    out = {}
    for item in items:
        case, _, val = item.rpartition("=")
        try:
            eps = float(val)
        except ValueError:
            raise InputError(f"--target-error expects an error EPS or CASE=EPS, got {item!r}") from None
        if not case and len(items) > 1:
            raise InputError("--target-error takes one EPS for every case, or CASE=EPS for each case, not both")
        out[case] = eps
    return out.get("", None) if "" in out else out


def _check_plot(path) -> None:
    """A figure asked for is checked before the study runs: writable, and matplotlib there to draw it."""
    if path:
        check_writable(path)
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            raise InputError("plotting needs matplotlib: pip install 'warp-sph[plot]' (or drop --plot)") from None


def cmd_study(args) -> int:
    cfg = _study_inputs(args)
    if not cfg.get("resolutions"):
        raise InputError("a study needs resolutions (--resolutions DX ... or the config file)")
    workers = cfg.get("workers")
    if workers is not None and (not isinstance(workers, int) or workers < 1):
        raise InputError(f"workers must be an integer >= 1, got {workers!r}")
    executor = cfg.get("executor")
    if executor not in (None, "serial", "together", "processes", "dask"):
        raise InputError(f"executor must be serial, together, processes or dask, got {executor!r}")
    if executor is None:
        executor = "dask" if cfg.get("scheduler") or cfg.get("gpus") is not None else \
            "serial" if int(workers or 1) == 1 else "processes"
    _check_plot(args.plot)
    res = study(cfg["cases"], cfg.get("operators"), cfg["resolutions"], kernels=cfg.get("kernels", ["wendland_c2"]),
                dtypes=cfg.get("dtypes", ["float64"]), device=cfg.get("device"), repeats=cfg.get("repeats", 3),
                dims=cfg.get("dims", [2]), seed=cfg.get("seed", 0), params=cfg["params"], out=cfg.get("out"),
                executor=executor, workers=workers,
                progress=progress_default(args), pairings=cfg.get("pairings"), target_error=cfg.get("target_error"),
                scheduler=cfg.get("scheduler"), gpus=cfg.get("gpus"))
    plot = res.plot(args.plot) if args.plot else None
    costs = res.cost_at_accuracy()
    if args.json:
        print_json({"rows": [row_as_json(r) for r in res.rows], "orders": res.orders(),
                    "pareto": [r["key"] for r in res.pareto()], "cost_at_accuracy": costs, "skipped": res.skipped,
                    "out": res.out, "plot": plot})
        return 0
    errs = res.error_columns()
    print(f"{len(res.rows)} rows ({res.skipped} resumed from {res.out})" if res.skipped else f"{len(res.rows)} rows")
    cards = sorted({r.get("device_name") or "" for r in res.rows} - {""})
    if cards:
        print("device: " + "; ".join(cards))
    print(f"{'case':20s} {'operators':44s} {'dx':>8s} {'N':>7s} {'status':>8s} {'time [s]':>10s}  errors")
    for r in res.rows:
        e = " ".join(f"{c[6:]}={r[c]:.3g}" for c in errs if isinstance(r.get(c), float) and np.isfinite(r[c]))
        npart = r["particles"]
        npart = int(npart) if isinstance(npart, (int, float)) and np.isfinite(npart) else 0
        wall = r["wall_time_s"]
        wall = f"{wall:10.3g}" if isinstance(wall, (int, float)) and math.isfinite(wall) else f"{'-':>10s}"
        if r["status"] in ("refused", "error"):
            e = f"{r['status']}: " + str(r["failure"])  # the whole reason: it says what to change
        elif r["status"] == "suspect":
            e = f"{e}  [{r['failure']}]"
        elif r["status"] == "failed":
            f = row_as_json(r)["failure"] or {}
            e = (f"failed at t = {fmt(f.get('time'))}: {f.get('reason')} in {f.get('field')}" if isinstance(f, dict)
                 else f"failed: {f}")
        print(f"{r['case']:20s} {r.get('pairing') or r['operators']:44s} {r['dx']:8.4g} {npart:7d} "
              f"{r['status']:>8s} {wall}  {e}")
    print("observed orders:")
    for o in res.orders():
        print(f"  {o['case']:20s} {o.get('pairing') or o['operators']:44s} {o['error'][6:]:>16s} order "
              f"{o['order']:.2f}")
    shown = set()
    for c in costs:
        if (c["case"], c["target"]) not in shown:
            shown.add((c["case"], c["target"]))
            print(f"cost at equal accuracy, {c['case']}: {c['error'][6:]} <= {c['target']:.3g} "
                  f"({c['target_from']}):")
        if c["status"] == "not_reached":
            what = f"not reached ({c['note']})"
        else:
            bound = "<= " if c["status"] == "upper_bound" else ""
            what = (f"{bound}{c['wall_time_s']:.3g} s, {bound}{c['particles']:.0f} particles"
                    + (f" ({c['note']})" if c["note"] else ""))
        print(f"  {c.get('pairing') or c['operators']:44s} {what}")
    if res.out:
        print(f"table: {res.out}/table.csv, {res.out}/study.h5, manifest {res.out}/manifest.json")
    if plot:
        print(f"plot: {plot}")
    return 0


def cmd_stability(args) -> int:
    params = parse_sets(args.set)
    _check_plot(args.plot)
    if not args.operators and not args.pairings:
        raise InputError("a stability map needs operators or pairings (--operators NAME ... or --pairings A/B ...)")
    if args.workers is not None and args.workers < 1:
        raise InputError(f"workers must be an integer >= 1, got {args.workers!r}")
    executor = args.executor or ("dask" if args.scheduler or args.gpus is not None else
                                 "serial" if int(args.workers or 1) == 1 else "processes")
    if args.plot:
        stem = args.plot.rsplit(".", 1)[0]
        for ext in (".csv", ".h5"):
            check_writable(stem + ext)
    res = stability(args.case, args.operators, sweep=args.sweep, values=args.values, params=params, out=args.out,
                    progress=progress_default(args), pairings=args.pairings,
                    executor=executor, workers=args.workers,
                    scheduler=args.scheduler, gpus=args.gpus)
    files = []
    if args.out:
        files += [f"{args.out}/stability.csv", f"{args.out}/stability.h5"]
    if args.plot:
        plot_stability(res, args.plot)
        files += [args.plot, *save_stability_map(res, args.plot)]
    if args.json:
        print_json({"case": res["case"], "sweep": res["sweep"], "values": res["values"], "map": res["map"],
                    "rows": [row_as_json(r) for r in res["rows"]], "files": files})
        return 0
    print(f"stability map: {args.case}, sweep {res['sweep']} over {fmt(res['values'])}")
    labels = {r["operators"]: r.get("pairing") or r["operators"] for r in res["rows"]}
    for op, m in res["map"].items():
        if "refused" in m:
            print(f"  {labels[op]:44s} refused: {m['refused']}")
            continue
        if m["failed_at"] is not None:
            f = m.get("failure") or {}
            why = (f" ({f.get('reason')} in {f.get('field')}, particle {f.get('particle')})"
                   if isinstance(f, dict) and f else "")
            failed = f"failed at {fmt(m['failed_at'])} (t = {m['time_to_failure']:.4g}{why})"
        else:
            failed = "never failed"
        print(f"  {labels[op]:44s} stable up to {fmt(m['stable_up_to'])}, {failed}")
    if files:
        print("files: " + ", ".join(files))
    return 0


# --------------------------------------------------------------------------------------------- parsers


def add_study_parser(sub, progress_help: str) -> None:
    """`warp-sph study`."""
    st = sub.add_parser("study", help="every operator on the same cases: error against run time, convergence orders, "
                        "Pareto front; resumable (--out), table in CSV and HDF5")
    st.add_argument("--config", help="TOML file with cases, operators, resolutions, kernels, dtypes, ... "
                    "(command-line values override it)")
    st.add_argument("--cases", nargs="+", help="case names (gradient_lattice, gradient_jittered, gradient_graded, "
                    "gradient_truncated, or scheme cases such as stoker)")
    st.add_argument("--operators", nargs="+", help="operator names (for the scheme's primary slot: flux, "
                    "pressure_gradient)")
    st.add_argument("--pairings", nargs="+", metavar="A/B", help="operator sets whose slots vary together: names in "
                    "the scheme's slot order (wcsph: divergence/pressure_gradient, e.g. classic/conservative "
                    "renormalised/renormalised_conservative) or slot=name,slot=name; one the scheme refuses is a "
                    "refused row with the reason")
    st.add_argument("--resolutions", nargs="+", type=float, help="dx values")
    st.add_argument("--kernels", nargs="+", help="smoothing kernels (default wendland_c2)")
    st.add_argument("--dtypes", nargs="+", choices=["float32", "float64"], help="default float64")
    st.add_argument("--dims", nargs="+", type=int, choices=[1, 2, 3], help="dimensions of operator-level cases")
    st.add_argument("--device", default=None, help="Warp device (default cpu, or $WARP_SPH_DEVICE)")
    st.add_argument("--repeats", type=int, default=None, help="timed repeats per row (median; default 3)")
    st.add_argument("--seed", type=int, default=None, help="seed of the random particle sets (default 0)")
    st.add_argument("--set", action="append", metavar="KEY=VALUE", help="case or scheme parameter for every row")
    st.add_argument("--out", default=None, help="folder for rows.jsonl (resume), table.csv, study.h5, manifest.json")
    st.add_argument("--workers", type=int, default=None, help="processes (default 1: serial, cleanest timings)")
    st.add_argument("--executor", choices=["serial", "together", "processes", "dask"], default=None, help="where "
                    "rows run: in this process one after another (serial) or all at once on the device (together: "
                    "a stream per run, the same errors, no timings), a local process pool (processes: the default "
                    "with --workers > 1) or dask.distributed (dask: pip install 'dask[distributed]'), each row a "
                    "task")
    st.add_argument("--scheduler", default=None, metavar="ADDRESS", help="dask scheduler address (tcp://host:8786); "
                    "default: a LocalCluster of --workers processes")
    st.add_argument("--gpus", default=None, metavar="all|0,2", help="dask LocalCluster with one worker per GPU, each "
                    "seeing its card alone; rows record the card's name (no CUDA device: CPU workers, with a "
                    "warning)")
    st.add_argument("--target-error", dest="target_error", nargs="+", default=None, metavar="EPS",
                    help="cost at equal accuracy: the wall time and particles each operator (set) needs to reach "
                    "this error, interpolated in log-log on its convergence curve (EPS for every case, or CASE=EPS; "
                    "default: the finest error every operator reaches)")
    st.add_argument("--plot", default=None, metavar="PNG", help="write the convergence / error-vs-cost figure")
    st.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None, help=progress_help)
    st.add_argument("--json", action="store_true", help="machine-readable output on stdout")
    st.set_defaults(func=cmd_study)


def add_stability_parser(sub, progress_help: str) -> None:
    """`warp-sph stability`."""
    sb = sub.add_parser("stability", help="sweep a parameter per operator until failure: the stability map")
    sb.add_argument("case", help="case name (see `warp-sph list`)")
    sb.add_argument("--operators", nargs="+", default=None, help="operator names (for the scheme's primary slot)")
    sb.add_argument("--pairings", nargs="+", default=None, metavar="A/B", help="operator sets whose slots vary "
                    "together, as in `study --pairings` (wcsph: divergence/pressure_gradient)")
    sb.add_argument("--sweep", default="cfl", help="built-in sweep (" + ", ".join(f"{k}: {v[2]}" for k, v in
                    SWEEPS.items()) + ") or any parameter name (with --values)")
    sb.add_argument("--values", nargs="+", type=float, default=None, help="values of the swept parameter, easiest "
                    "first (default: the built-in sweep's)")
    sb.add_argument("--set", action="append", metavar="KEY=VALUE", help="case or scheme parameter for every run")
    sb.add_argument("--out", default=None, help="folder for the map's rows.jsonl (resumable), its study table and "
                    "the map as stability.csv / stability.h5")
    sb.add_argument("--plot", default=None, metavar="PNG", help="write the stability map figure, and the map as "
                    "CSV and HDF5 beside it (same name, .csv / .h5; read back by warp_sph.read_stability_map)")
    sb.add_argument("--workers", type=int, default=None, help="processes (default 1: serial)")
    sb.add_argument("--executor", choices=["serial", "processes", "dask"], default=None, help="as in `study`")
    sb.add_argument("--scheduler", default=None, metavar="ADDRESS", help="dask scheduler address, as in `study`")
    sb.add_argument("--gpus", default=None, metavar="all|0,2", help="one dask worker per GPU, as in `study`")
    sb.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None, help=progress_help)
    sb.add_argument("--json", action="store_true", help="machine-readable output on stdout")
    sb.set_defaults(func=cmd_stability)
