"""The cost of the first-moment corrected operators, and the row-sum solve on a large float32 set (issue 37).

    python bench/sphinx_cost.py [--device cuda:0] [--n 20 40 80] [--dtype float64 float32] [--big 4e6]
                                [--json FILE]

1. Per 2-D set (periodic, 30 % jitter, h varying +-30 % per particle, warp_sph.tools.refinement's sets): for
   sphinx, consistent_linear, lacome_consistent and renormalised, the set-up (Evaluator, correction matrices, the
   row-sum / moment solves: the first gradient call) and one evaluation after it (median of 10), the CG
   iterations, the moment residual, the pointwise error of the smooth field's gradient; observed orders.
2. --big N: lacome_consistent on N random-order jittered particles in float32 (the set on which the row-sum solve
   stalled above its tolerance and raised, bench/targets.py gpu at commit b9bd811): the report (usable, stalled,
   residual) and the seconds.
Prints a table per part; --json writes the rows.
"""

import argparse
import json
import time

import numpy as np
from _timing import median_time


def cost_rows(ns, dtypes, device, operators):
    import warp_sph
    from warp_sph.particles import smooth_field_at
    from warp_sph.tools.refinement import refinement_set

    rows = []
    for dtype in dtypes:
        for n in ns:
            p = refinement_set(n, 2, "noise")
            f, exact = smooth_field_at(p.positions, p.box)
            for op in operators:
                t0 = time.perf_counter()
                ev = warp_sph.Evaluator(p, dtype=dtype, device=device)
                D = ev.gradient(f, op)
                setup = time.perf_counter() - t0
                fw, out = ev.device_values(f), ev.output(1)
                once = median_time(lambda: ev.launch(op, fw, out), ev.device, 10)
                rep = ev.info(op).row_sum
                err = float(np.sqrt(np.sum((D - exact) ** 2) / np.sum(exact**2)))
                row = {"dtype": dtype, "n": n, "particles": p.n, "operator": op, "setup_s": setup, "eval_s": once,
                       "error": err, "iterations": int(rep.moment_iterations + rep.iterations) if rep else 0,
                       "moments": float(rep.moment_residual) if rep and rep.moment_iterations else None,
                       "usable": bool(rep.usable) if rep else True}
                rows.append(row)
                print(f"{dtype:8s} n={n:4d} {op:18s} set-up {setup:8.3f} s  eval {once * 1e3:8.3f} ms  "
                      f"error {err:.4g}  CG {row['iterations']:6d}  moments {row['moments']}", flush=True)
    return rows


def big_row(n, device):
    import warp_sph
    from warp_sph.particles import make_set

    m = int(round(n ** 0.5))
    p = make_set("jittered", m, 2)
    perm = np.random.default_rng(0).permutation(p.n)
    p = warp_sph.Particles(p.positions[perm], p.volumes[perm], p.h[perm], box=p.box, periodic=p.periodic)
    t0 = time.perf_counter()
    ev = warp_sph.Evaluator(p, dtype="float32", device=device)
    q, rep = ev.row_sum("lacome_consistent")
    dt = time.perf_counter() - t0
    row = {"particles": p.n, "usable": rep.usable, "converged": rep.converged, "stalled": rep.stalled,
           "residual": rep.residual, "floor": rep.floor, "iterations": rep.iterations, "seconds": dt}
    print(f"lacome_consistent float32 {p.n} particles: usable {rep.usable} converged {rep.converged} stalled "
          f"{rep.stalled} residual {rep.residual:.3g} (floor {rep.floor:.3g}) after {rep.iterations} iterations, "
          f"{dt:.1f} s", flush=True)
    return row


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default=None)
    ap.add_argument("--n", type=int, nargs="+", default=[20, 40])
    ap.add_argument("--dtype", nargs="+", default=["float64"])
    ap.add_argument("--operators", nargs="+", default=["sphinx", "consistent_linear", "lacome_consistent",
                                                         "renormalised"])
    ap.add_argument("--big", type=float, default=0.0)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    import warp as wp

    import warp_sph

    warp_sph.base.config.init()
    device = args.device or "cpu"
    print(f"warp {wp.__version__}, warp-sph {warp_sph.__version__}, device {wp.get_device(device).name}")
    out = {"device": wp.get_device(device).name, "cost": cost_rows(args.n, args.dtype, device, args.operators)}
    if args.big:
        out["big"] = big_row(args.big, device)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
