"""Ensembles on one device (issue #39 item 5): a study's independent small runs one after another (the serial
executor) against a local pool of processes sharing the device, in one run: the whole study's wall time, and
whether every row's errors equal the serial ones (bit for bit). A first serial pass compiles every variant into the
kernel cache (timed and reported as "cold"), so that the timed passes load kernels instead of compiling them.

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
    ap.add_argument("--workers", type=int, nargs="+", default=[4, 8])
    ap.add_argument("--json", default=None)
    args = ap.parse_args()

    import warp as wp

    from warp_sph.tools.rows import device_name

    wp.config.quiet = True
    card = device_name(args.device)
    cold, rows0 = one_pass(args, "serial", None)
    n = len(rows0)
    sizes = sorted({int(r["particles"]) for r in rows0.values()})
    bad = [k for k, r in rows0.items() if r["status"] != "ok"]
    print(f"device: {card}; {n} runs of {args.case} ({sizes[0]}..{sizes[-1]} particles, t_end {args.t_end}): "
          f"{len(pairings := args.pairings)} pairings x {len(args.dx)} dx x {len(args.dtypes)} dtypes"
          + (f"; not ok: {bad}" if bad else ""))
    print(f"  cold serial pass (compiles every variant): {cold:.1f} s")
    out = {"device": card, "runs": n, "particles": sizes, "pairings": pairings, "cold_s": cold, "passes": []}
    serial, rows_s = one_pass(args, "serial", None)
    steps = sum(int(r["steps"]) for r in rows_s.values())
    print(f"  serial: {serial:.2f} s ({steps} steps in all)")
    out["passes"].append({"executor": "serial", "workers": 1, "wall_s": serial, "speedup": 1.0, "equal": True})
    for w in args.workers:
        wall, rows = one_pass(args, "processes", w)
        equal = rows.keys() == rows_s.keys() and all(errors_of(rows[k]) == errors_of(rows_s[k]) for k in rows)
        print(f"  processes x {w}: {wall:.2f} s, {serial / wall:.2f}x the serial pass; errors equal to the serial "
              f"rows: {equal}")
        out["passes"].append({"executor": "processes", "workers": w, "wall_s": wall, "speedup": serial / wall,
                              "equal": equal})
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
