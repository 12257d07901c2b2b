"""The two neighbour searches side by side in one run (issue #39): Warp's wp.HashGrid (the default) and the
library's own counting-sort cells, alternating, on the same sets: the grid build, a gradient pass by grid walk
and through a neighbour list (and one list fill), and the dam break through `simulate` with the default
pairing (the neighbour list on, as users run it). Results must be bit-identical; the script says whether they are.

    python bench/neighbour_search.py [--device cpu|cuda:0] [--n 40000] [--n3 27000] [--dx 0.02] [--steps 200]
                                     [--dtype float32] [--rounds 3] [--json FILE]
"""

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # the repository
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from _timing import median_time, write_rows  # noqa: E402

SEARCHES = ("hashgrid", "cells")


def passes(rows, device, n, dim, dtype, repeats, rounds):
    """Grid build, gradient by grid walk, gradient through a list and one list fill, per search."""
    import numpy as np

    import warp_sph
    from warp_sph.particles import make_set

    p = make_set("jittered", int(round(n ** (1.0 / dim))), dim)
    f = np.sin(2 * np.pi * p.positions[:, 0])
    times = {(s, k): [] for s in SEARCHES for k in ("build", "walk", "list", "fill")}
    results = {}
    for r in range(rounds):
        for s in (SEARCHES if r % 2 == 0 else SEARCHES[::-1]):
            ev = warp_sph.Evaluator(p, dtype=dtype, device=device, neighbour_search=s)
            fw, out = ev.device_values(f), ev.output(1)
            times[s, "build"].append(median_time(lambda: ev.grid.build(ev.x), device, repeats))
            times[s, "walk"].append(median_time(lambda: ev.launch("classic", fw, out), device, repeats))
            results[s, "walk"] = out.numpy().copy()
            el = warp_sph.Evaluator(p, dtype=dtype, device=device, neighbour_search=s, neighbour_list=True)
            fl, ol = el.device_values(f), el.output(1)
            times[s, "list"].append(median_time(lambda: el.launch("classic", fl, ol), device, repeats))
            results[s, "list"] = ol.numpy().copy()

            def refill():
                el.grid.invalidate()
                el.grid.build(el.x)

            times[s, "fill"].append(median_time(refill, device, max(3, repeats // 4)))
            del ev, el
    same = all(np.array_equal(results["hashgrid", k], results["cells", k]) for k in ("walk", "list"))
    print(f"[{device}] {dim}-D {dtype}, {p.n} particles (best of {rounds} rounds of medians; bit-identical: {same})")
    for k, what in (("build", "grid build"), ("walk", "gradient classic, grid walk"),
                    ("list", "gradient classic, neighbour list"), ("fill", "list fill (grid build + fill)")):
        t = {s: min(times[s, k]) for s in SEARCHES}
        print(f"    {what:34s} hashgrid {t['hashgrid'] * 1e3:9.3f} ms   cells {t['cells'] * 1e3:9.3f} ms   "
              f"hashgrid / cells {t['hashgrid'] / t['cells']:.2f}")
        rows.append({"what": f"{what} {dim}-D N={p.n}", "device": device, "dtype": dtype, "particles": p.n,
                     "hashgrid_s": t["hashgrid"], "cells_s": t["cells"], "bit_identical": same})


def dam_break(rows, device, dx, steps, dtype, rounds):
    """The dam break through simulate, the default pairing and neighbour list, per search."""
    import numpy as np

    import warp_sph

    kw = dict(dx=dx, dtype=dtype, device=device, t_end=10.0, max_steps=steps)
    for s in SEARCHES:  # compile first, on a small set of the same case
        warp_sph.simulate("dam_break", **dict(kw, dx=max(dx, 0.05), max_steps=2), neighbour_search=s)
    rate = {s: [] for s in SEARCHES}
    fields = {}
    for r in range(rounds):
        for s in (SEARCHES if r % 2 == 0 else SEARCHES[::-1]):
            res = warp_sph.simulate("dam_break", neighbour_search=s, **kw)
            total = res.particles + res.summary["wall_particles"]
            rate[s].append(res.particle_steps_per_s * total / res.particles)
            fields[s] = res.fields
    same = all(np.array_equal(fields["hashgrid"][k], fields["cells"][k]) for k in fields["cells"])
    best = {s: max(v) for s, v in rate.items()}
    print(f"[{device}] dam break dx = {dx} ({total} particles with walls), {steps} steps, {dtype}, defaults "
          f"(bit-identical: {same})")
    print(f"    particle-steps/s: hashgrid {best['hashgrid']:.3e}   cells {best['cells']:.3e}   step "
          f"{total / best['hashgrid'] * 1e3:.3f} / {total / best['cells'] * 1e3:.3f} ms   hashgrid / cells "
          f"{best['cells'] / best['hashgrid']:.2f} (time)")
    rows.append({"what": f"dam break dx={dx} {steps} steps", "device": device, "dtype": dtype, "particles": total,
                 "hashgrid_rate": best["hashgrid"], "cells_rate": best["cells"], "bit_identical": same})


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--n", type=float, default=40000, help="2-D set size (0: skip)")
    ap.add_argument("--n3", type=float, default=27000, help="3-D set size (0: skip)")
    ap.add_argument("--dx", type=float, default=0.02, help="dam-break spacing (0: skip)")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--dtype", default="float32")
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    import warp as wp

    import warp_sph.base.config

    warp_sph.base.config.init(a.device)
    print(f"device: {wp.get_device(a.device).name} ({a.device}); warp {wp.__version__}")
    rows = []
    for n, dim in ((a.n, 2), (a.n3, 3)):
        if n:
            passes(rows, a.device, n, dim, a.dtype, a.repeats, a.rounds)
    if a.dx:
        dam_break(rows, a.device, a.dx, a.steps, a.dtype, a.rounds)
    write_rows(a.json, rows)


if __name__ == "__main__":
    main()
