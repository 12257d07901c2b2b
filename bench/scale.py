"""Throughput against particle count on one device: the 2-D gradient pass and the 2-D dam-break step, from 1e5
particles up to what fits (in device memory and in the time given), with the bytes each particle costs.

    python bench/scale.py --device cuda:0 --budget-s 240 --json scale.json --png bench/scale.png

Gradient: `classic`, float32, jittered lattice (0.2 dx), periodic unit square, h = 1.3 dx, Wendland C2, sorted
by cell (the Evaluator's default); median of --repeats passes after two warm-ups. Dam break: float32, classic /
conservative (as bench/targets.py), the default chunk, --steps steps after a 2-step run that compiles, rate counting fluid and walls (PySPH's count).
The dam breaks run first, in ascending N, so that the memory pool's high-water mark after each run minus what
was in use before it is that run's peak (bytes per particle: peak / particles with walls); the gradient's
figure is what its Evaluator holds (in use after set-up minus before). N grows by --factor while the next point's
predicted time (set-up per particle measured so far) fits the budget and its predicted memory (bytes per particle
measured so far) fits 90 % of the free device memory; the largest N that would fit in memory is printed from the
measured bytes per particle. The figure: particle-steps (updates) per second and ns per particle-step against N.
"""

import argparse
import json
import math
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from targets import PAIRING, dam_break_set  # noqa: E402  (the pairing and the sets of bench/targets.py)


def _sync(device):
    import warp as wp

    wp.synchronize_device(device)


def _mem(device, high=False):
    import warp as wp

    try:
        _sync(device)
        return int((wp.get_mempool_used_mem_high if high else wp.get_mempool_used_mem_current)(device))
    except Exception:  # CPU, or no memory pool
        return None


def _free(device):
    import warp as wp

    d = wp.get_device(device)
    return int(d.free_memory) if d.is_cuda else None


def gradient_point(device, n, repeats, op="classic"):
    import numpy as np

    import warp_sph
    from _timing import median_time
    from warp_sph.particles import make_set

    t0 = time.perf_counter()
    m = int(round(math.sqrt(n)))
    p = make_set("jittered", m, 2)
    f = np.sin(2 * np.pi * p.positions[:, 0])
    m0 = _mem(device)
    ev = warp_sph.Evaluator(p, dtype="float32", device=device)
    fw = ev.device_values(f)
    out = ev.output(1)
    m1 = _mem(device)
    setup = time.perf_counter() - t0
    t = median_time(lambda: ev.launch(op, fw, out), device, repeats)
    g = out.numpy()
    ok = bool(np.all(np.isfinite(g)))
    del ev, fw, out
    return dict(kind="gradient", n=p.n, particles=p.n, s=t, rate=p.n / t, ns_per_particle=1e9 * t / p.n,
                setup_s=setup, bytes_per_particle=(m1 - m0) / p.n if m0 is not None else None, finite=ok)


def dam_break_point(device, n, steps, dim=2, skin=0.0):
    import warp_sph

    case, dx, extra = dam_break_set(n, dim)
    if dim == 2:
        extra = dict(extra, shifting=False)  # (the 3-D cases have no shifting)
    t0 = time.perf_counter()
    before, high0 = _mem(device), _mem(device, high=True)
    r = warp_sph.simulate(case, dx=dx, dtype="float32", device=device, t_end=10.0, max_steps=steps,
                          operators=PAIRING, neighbour_skin=skin, **extra)  # as bench/targets.py: no shifting
    high1 = _mem(device, high=True)
    after = _mem(device)
    total = r.particles + r.summary["wall_particles"]
    rate = r.particle_steps_per_s * total / r.particles
    peak = (high1 - before) / total if (before is not None and high1 > high0) else None
    return dict(kind="dam_break", n=r.particles, particles=total, steps=r.steps, rate=rate,
                ns_per_particle=1e9 / rate, step_s=total / rate, wall_s=time.perf_counter() - t0,
                setup_s=time.perf_counter() - t0 - r.steps * total / rate, status=r.status,
                bytes_per_particle=peak, leftover_bytes=(after - before) if before is not None else None)


def sweep(kind, device, start, factor, budget_s, t_start, fn, cap=None):
    points = []
    n = start
    free0 = _free(device)
    while True:
        if cap and n > cap:
            break
        if points:
            last = points[-1]
            per = last["wall_s_point"] / last["particles"]
            left = budget_s - (time.perf_counter() - t_start)
            if per * n * 1.2 > left:
                print(f"[{kind}] N = {n:.3g} would take ~{per * n:.0f} s, {left:.0f} s left: stop", flush=True)
                break
            bpp = last.get("bytes_per_particle")
            if bpp and free0 and bpp * n > 0.9 * free0:
                print(f"[{kind}] N = {n:.3g} would need ~{bpp * n / 2**30:.1f} GiB of {free0 / 2**30:.1f} free: stop")
                break
        t0 = time.perf_counter()
        try:
            r = fn(n)
        except Exception as e:  # out of memory, most likely: the previous point is the largest that ran
            print(f"[{kind}] N = {n:.3g} failed: {type(e).__name__}: {e}", flush=True)
            break
        r["wall_s_point"] = time.perf_counter() - t0
        points.append(r)
        bpp = r.get("bytes_per_particle")
        print(f"[{kind}] N = {r['particles']:>10d}  {r['rate']:.3e} /s  {r['ns_per_particle']:.3f} ns per "
              f"particle{'-step' if kind == 'dam_break' else ''}  "
              + (f"{bpp:.0f} B/particle  " if bpp else "") + f"({r['wall_s_point']:.1f} s incl. set-up)", flush=True)
        n = n * factor
    return points


def plot(res, path, card):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(1, 2, figsize=(11, 4.2))
    for kind, label in (("gradient", "gradient pass (classic), 2-D"),
                        ("dam_break", f"dam-break step, {res.get('dim', 2)}-D")):
        pts = res[kind]
        if not pts:
            continue
        n = [p["particles"] for p in pts]
        axs[0].loglog(n, [p["rate"] for p in pts], "o-", label=label)
        axs[1].loglog(n, [p["ns_per_particle"] for p in pts], "o-", label=label)
    axs[0].set_ylabel("particle-updates (steps) per second")
    axs[1].set_ylabel("ns per particle-update (step)")
    for a in axs:
        a.set_xlabel("particles (dam break: fluid + walls)")
        a.grid(True, which="both", alpha=0.3)
        a.legend()
    fig.suptitle(f"warp-sph, float32, {card} (bench/scale.py)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--start", type=float, default=1e5)
    ap.add_argument("--factor", type=float, default=2.0)
    ap.add_argument("--max-n", type=float, default=None, help="largest N tried (default: none)")
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--budget-s", type=float, default=240.0, help="wall seconds for the whole sweep")
    ap.add_argument("--dam-share", type=float, default=0.5, help="share of the budget for the dam breaks")
    ap.add_argument("--dim", type=int, default=2, choices=(2, 3),
                    help="dam break in 2-D, or 3-D (dam_break_3d, width a; the gradient sweep is then left out)")
    ap.add_argument("--skin", type=float, default=0.0,
                    help="neighbour_skin of the dam breaks (default 0: the grid, the least memory, as the 2026-12-23 "
                         "H100 sweeps; the scheme's default is 0.15)")
    ap.add_argument("--json", default=None)
    ap.add_argument("--png", default=os.path.join(HERE, "scale.png"))
    args = ap.parse_args()

    import warp as wp

    import warp_sph

    warp_sph.base.config.init()
    card = wp.get_device(args.device).name
    print(f"warp {wp.__version__}, warp-sph {warp_sph.__version__}, device {args.device}: {card}; free "
          f"{(_free(args.device) or 0) / 2**30:.1f} GiB", flush=True)
    t0 = time.perf_counter()
    # compile both first (a small run each), so that no point pays for it
    dam_break_point(args.device, 2e3 if args.dim == 3 else 800, 2, args.dim, args.skin)
    if args.dim == 2:
        gradient_point(args.device, 1e4, 2)
    print(f"compiled in {time.perf_counter() - t0:.1f} s", flush=True)
    res = {"device": args.device, "device_name": card, "warp": wp.__version__, "dim": args.dim, "skin": args.skin}
    t1 = time.perf_counter()
    share = args.dam_share if args.dim == 2 else 1.0
    res["dam_break"] = sweep("dam_break", args.device, args.start, args.factor, args.budget_s * share, t1,
                             lambda n: dam_break_point(args.device, n, args.steps, args.dim, args.skin), args.max_n)
    t2 = time.perf_counter()
    res["gradient"] = [] if args.dim == 3 else sweep(
        "gradient", args.device, args.start, args.factor, args.budget_s - (t2 - t0), t2,
        lambda n: gradient_point(args.device, n, args.repeats), args.max_n)
    free = _free(args.device)
    for kind in ("dam_break", "gradient"):
        pts = res[kind]
        if not pts:
            continue
        best = min(pts, key=lambda p: p["ns_per_particle"])
        bpp = [p["bytes_per_particle"] for p in pts if p.get("bytes_per_particle")]
        fit = int(0.9 * free / bpp[-1]) if (bpp and free) else None
        res[f"{kind}_summary"] = dict(best_n=best["particles"], best_ns=best["ns_per_particle"],
                                      bytes_per_particle=bpp[-1] if bpp else None, largest_n_fitting=fit,
                                      largest_n_run=pts[-1]["particles"])
        print(f"{kind}: lowest cost {best['ns_per_particle']:.3f} ns per particle at N = {best['particles']}; "
              + (f"{bpp[-1]:.0f} B per particle -> ~{fit:.3g} particles fit in 90 % of the free memory; "
                 if fit else "") + f"largest run {pts[-1]['particles']}", flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(res, fh, indent=1)
    if args.png:
        try:
            plot(res, args.png, card)
        except Exception as e:  # no matplotlib: the JSON holds every point
            print(f"no figure: {type(e).__name__}: {e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
