"""Ensembles on one device (issue #39 item 5), in one run: independent small runs one after another
(`simulate` in a loop), all at once in one process (`simulate_together`: each run on a CUDA stream of its own,
chunks interleaved) and, with --workers, a study's local pool of processes sharing the device. The wall time of
each, and whether every run's fields and diagnostics (the pool: every row's errors) equal the serial ones bit for
bit. A first serial pass compiles every variant into the kernel cache (timed and reported as "cold").

    python bench/ensembles.py [--device cuda:0] [--case taylor_green] [--dx 0.01 0.008 0.006 0.005]
                              [--pairings classic/conservative renormalised/renormalised_conservative ...]
                              [--dtypes float32 float64] [--t-end 0.1] [--workers 4 8] [--json FILE]
"""

import argparse
import json
import os
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # the repository

PAIRINGS = ("classic/conservative", "renormalised/renormalised_conservative",
            "lacome_consistent_strong/lacome_consistent", "consistent_linear_strong/consistent_linear")


def one_pass(args, executor, workers):
    import warp_sph

    with tempfile.TemporaryDirectory() as out:  # no resume: every row runs
        t0 = time.perf_counter()
        res = warp_sph.study([args.case], pairings=list(args.pairings), resolutions=list(args.dx),
                             dtypes=tuple(args.dtypes), device=args.device, repeats=1, executor=executor,
                             workers=workers, progress=False, params={"t_end": args.t_end}, out=out)
        wall = time.perf_counter() - t0
    rows = {(r["operators"], r["dx"], r["dtype"]): r for r in res.rows}
    return wall, rows


def run_list(args):
    out = []
    for pair in args.pairings:
        d, g = pair.split("/")
        for dx in args.dx:
            for dt in args.dtypes:
                out.append(dict(case=args.case, operators={"divergence": d, "pressure_gradient": g}, dx=dx,
                                dtype=dt, t_end=args.t_end, device=args.device, diag_every=args.diag_every))
    return out


def same_run(a, b):
    import numpy as np

    return (a.status == b.status and a.steps == b.steps and a.fields.keys() == b.fields.keys()
            and all(np.array_equal(a.fields[k], b.fields[k]) for k in a.fields)
            and all(np.array_equal(np.asarray(a.diagnostics[k]), np.asarray(b.diagnostics[k]), equal_nan=True)
                    for k in b.diagnostics))


def errors_of(row):
    return {k: row[k] for k in row if k.startswith("error_")}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--case", default="taylor_green")
    ap.add_argument("--dx", type=float, nargs="+", default=[0.01, 0.008, 0.006, 0.005])
    ap.add_argument("--pairings", nargs="+", default=list(PAIRINGS))
    ap.add_argument("--dtypes", nargs="+", default=["float32", "float64"])
    ap.add_argument("--t-end", dest="t_end", type=float, default=0.1)
    ap.add_argument("--workers", type=int, nargs="*", default=[], help="study process pools to compare (none by "
                    "default: 4 and 8 shared an H200 at 0.7-1.1x the serial pass)")
    ap.add_argument("--diag-every", dest="diag_every", type=int, default=20, help="steps per chunk (the runs' "
                    "diag_every; each chunk's end is one host check per run)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()

    import warp as wp

    from warp_sph.tools.rows import device_name

    wp.config.quiet = True
    import warp_sph

    card = device_name(args.device)
    runs = run_list(args)
    t0 = time.perf_counter()
    ref = [warp_sph.simulate(**r) for r in runs]  # cold: compiles every variant
    cold = time.perf_counter() - t0
    sizes = sorted({r.particles for r in ref})
    bad = [(r.case, r.operators, r.params["dx"], r.status) for r in ref if r.status != "ok"]
    print(f"device: {card}; {len(runs)} runs of {args.case} ({sizes[0]}..{sizes[-1]} particles, t_end {args.t_end}): "
          f"{len(args.pairings)} pairings x {len(args.dx)} dx x {len(args.dtypes)} dtypes"
          + (f"; not ok: {bad}" if bad else ""))
    print(f"  cold serial pass (compiles every variant): {cold:.1f} s")
    out = {"device": card, "runs": len(runs), "particles": sizes, "pairings": args.pairings, "cold_s": cold,
           "passes": []}
    t0 = time.perf_counter()
    ser = [warp_sph.simulate(**r) for r in runs]
    serial = time.perf_counter() - t0
    steps = sum(r.steps for r in ser)
    print(f"  serial (simulate one by one): {serial:.2f} s ({steps} steps in all)")
    out["passes"].append({"executor": "serial", "workers": 1, "wall_s": serial, "speedup": 1.0, "equal": True})
    t0 = time.perf_counter()
    tog = warp_sph.simulate_together(runs)
    wall = time.perf_counter() - t0
    equal = all(same_run(a, b) for a, b in zip(tog, ser))
    print(f"  simulate_together: {wall:.2f} s, {serial / wall:.2f}x the serial pass; fields and diagnostics equal "
          f"to the serial runs: {equal}")
    out["passes"].append({"executor": "together", "workers": 1, "wall_s": wall, "speedup": serial / wall,
                          "equal": equal})
    if args.workers:
        _, rows_s = one_pass(args, "serial", None)
    for w in args.workers:
        wall, rows = one_pass(args, "processes", w)
        equal = rows.keys() == rows_s.keys() and all(errors_of(rows[k]) == errors_of(rows_s[k]) for k in rows)
        print(f"  study, processes x {w}: {wall:.2f} s, {serial / wall:.2f}x the serial pass; errors equal to the "
              f"serial study's rows: {equal}")
        out["passes"].append({"executor": "processes", "workers": w, "wall_s": wall, "speedup": serial / wall,
                              "equal": equal})
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
