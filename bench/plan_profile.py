"""Where a recorded step goes, per launch and per plan item, on the CPU (issue #14): the companion of
`step_breakdown.py`, whose rows are whole passes launched eagerly.

    python bench/plan_profile.py                       # the listed dam break of pysph_side_by_side.py, 2 threads
    python bench/plan_profile.py --threads 1 --skin 0 --dtype float64

Two tables, both from the solver of `pysph_side_by_side.py` (the dam break at dx 0.03, classic/conservative,
shifting off, PySPH's parameters) after a warm-up:

* per launch: every launch of one step recorded (``record_cmd``) and replayed `repeats` times on one thread,
  the gathers unsplit (a recorded launch costs ~2 us, so these are the kernels' own times), in the step's order;
* per plan item: the run loop's recorded plan, each item of its replay timed over a run to `--t-end`: the CPU
  graphs (the element-wise passes between gathers), each split site (its pieces on the calling and the pool
  threads, timed inside as well: how late the pool thread starts), the sub-plans of `launch.when`.
"""

import argparse
import collections
import os
import sys
import time


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--skin", type=float, default=0.15)
    ap.add_argument("--dtype", default="float32")
    ap.add_argument("--dx", type=float, default=0.03)
    ap.add_argument("--t-end", type=float, default=0.3)
    ap.add_argument("--repeats", type=int, default=200)
    a = ap.parse_args(argv)
    os.environ["WARP_SPH_THREADS"] = str(a.threads)  # read at each gather launch
    import warp as wp

    import warp_sph
    from warp_sph.base import launch

    kw = dict(dx=a.dx, dtype=a.dtype, device="cpu", shifting=False, neighbour_skin=a.skin, diffusion="none",
              cfl=0.3, operators={"divergence": "classic", "pressure_gradient": "conservative"})
    print(f"dam break dx = {a.dx}, {a.dtype}, neighbour_skin {a.skin}, {a.threads} thread(s); {os.cpu_count()} "
          f"logical CPUs; load {os.getloadavg()[0]:.2f}")

    # ---- per launch: one step's launches, each replayed alone
    s = warp_sph.build_solver("dam_break", t_end=10.0, **kw)
    for _ in range(300):
        s.step()
    cmds = []
    plain = wp.launch

    def recording(kernel, *args, **kwargs):
        if kwargs.get("record_cmd"):
            return plain(kernel, *args, **kwargs)
        kwargs["record_cmd"] = True
        c = plain(kernel, *args, **kwargs)
        cmds.append((kernel.key, c))
        c.launch()

    wp.launch = recording
    os.environ["WARP_SPH_THREADS"] = "1"  # the gathers as single launches too (recorded like the others)
    try:
        s.step()
    finally:
        wp.launch = plain
        os.environ["WARP_SPH_THREADS"] = str(a.threads)
    print("\n| launch (one step, in order) | us |\n|---|---|")
    total = 0.0
    for key, c in cmds:
        for _ in range(5):
            c.launch()
        t = time.perf_counter()
        for _ in range(a.repeats):
            c.launch()
        dt = (time.perf_counter() - t) / a.repeats
        total += dt
        print(f"| {key} | {dt * 1e6:.1f} |")
    print(f"| all of them | {total * 1e6:.1f} |")

    # ---- per plan item: the run loop's plan, its replay timed item by item
    times = collections.defaultdict(float)
    inside = collections.defaultdict(lambda: [0.0, 0.0, 0, None])

    class Timed:  # a piece of a split, timed on whichever thread runs it
        def __init__(self, cmd, slot, k):
            self.cmd, self.slot, self.k = cmd, slot, k

        def launch(self):
            t0 = time.perf_counter()
            self.cmd.launch()
            self.slot[self.k] += time.perf_counter() - t0

    def replay(plan):
        for kind, item in plan.items:
            t0 = time.perf_counter()
            if kind == "graph":
                wp.capture_launch(item)
                name = "CPU graphs (element-wise passes)"
            elif kind == "split":
                tuner, pieces = item
                name = f"split: {pieces[0].kernel.key}"
                if len(pieces) == 2:
                    rec = inside[name]
                    tuner.run([Timed(pieces[0], rec, 0), Timed(pieces[1], rec, 1)])
                    rec[2] += 1
                    rec[3] = tuner.split
                else:
                    tuner.run(pieces)
            else:
                name = "when (sub-plans, their items counted too)"
                if launch._flag_set(item[0]):
                    replay(item[1])
            times[name] += time.perf_counter() - t0

    launch.StepPlan.replay = replay
    warp_sph.simulate("dam_break", t_end=0.02, **kw)
    times.clear()
    inside.clear()
    r = warp_sph.simulate("dam_break", t_end=a.t_end, **kw)
    print(f"\n| plan item (run to t = {a.t_end}, {r.steps} steps) | ms per step |\n|---|---|")
    for name, v in sorted(times.items(), key=lambda kv: -kv[1]):
        print(f"| {name} | {v / r.steps * 1e3:.3f} |")
    if inside:
        print("\n| split site | first piece (ms) | second piece (ms, on the pool thread where split) | split at the end | "
              "runs |\n|---|---|---|---|---|")
        for name, (p0, p1, n, split) in inside.items():
            print(f"| {name} | {p0 / n * 1e3:.3f} | {p1 / n * 1e3:.3f} | {split} | {n} |")


if __name__ == "__main__":
    sys.exit(main())
