"""Where a dam-break step goes on the CPU: each pass of the wcsph step launched on its own, eagerly, many times,
against the whole step (the run loop's recorded plan), one thread and two. For issue #14: the next optimisation
should start from this table, not from the one of bench/PROFILING.md (another machine, older code).

    python bench/step_breakdown.py              # dx 0.03 (bench/targets.py cpu), float32, 1 and 2 threads
    python bench/step_breakdown.py --dx 0.02 --dtype float64 --pairing renormalised --repeats 200

The solver is bench/targets.py's dam break (classic/conservative, shifting off, cell-ordered) after a warm-up run
of 300 steps, so that the particles have left the lattice; every pass is timed on the same state (the passes
read and write the solver's own arrays; the state is restored after each one). Times are wall-clock medians of
`repeats` launches with wp.synchronize_device around them: eager launches, so each row also carries Warp's
~10 us Python launch cost (a recorded plan does not; the whole-step row is measured both ways).
"""

import argparse
import json
import os
import subprocess
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _timing import median_time  # noqa: E402  (the timer every benchmark shares)


def breakdown(dx, dtype, pairing, repeats, threads, skin=0.0):
    import warp_sph

    os.environ["WARP_SPH_THREADS"] = str(threads)  # read at each gather launch (warp_sph.base.launch.cpu_threads)
    ops = {"classic": {"divergence": "classic", "pressure_gradient": "conservative"},
           "renormalised": {"divergence": "renormalised", "pressure_gradient": "renormalised_conservative"}}[pairing]
    s = warp_sph.build_solver("dam_break", dx=dx, dtype=dtype, device="cpu", operators=ops, shifting=False,
                              t_end=10.0, neighbour_skin=skin)
    d = s.device
    for _ in range(300):  # off the lattice (the clock runs: dt from the solver's own bound)
        s.step()
    saved = {k: getattr(s, k).numpy().copy() for k in ("x", "v", "rho")}

    def restore():
        for k, v in saved.items():
            getattr(s, k).assign(v)

    def refill():
        s.grid.invalidate()
        s.grid.build(s.x)

    # with a list, build() is the staleness check, the grid and the fill only when stale (on the CPU)
    rows = [("list check (grid + fill only when stale)" if s.grid.listed else "hash grid build",
             lambda: s.grid.build(s.x))]
    if s.grid.listed:
        rows.append(("hash grid build + list refill", refill))
    # every declared pass of the right-hand side, as the solver's pipeline lists it (the grid build is timed above)
    rows += [(step.name, step.run) for step in s.rhs.steps() if step.name != "neighbours"]
    rows.append(("rates() (all of the above)", s.rates))
    rows.append(("choose dt", s.choose_dt))
    rows.append(("end of step (health)", s.end_of_step))
    rows.append(("whole step, eager", s.step))
    out = []
    s.grid.build(s.x)
    for name, fn in rows:
        t = median_time(fn, d, repeats)
        restore()
        out.append((name, t))
    # the whole step as the run loop runs it: a recorded plan of 20 steps (bench/targets.py's chunk)
    from warp_sph.base.launch import StepPlan

    def steps():
        for _ in range(20):
            s.step()
    plan = StepPlan(d).record(steps)
    restore()
    t = median_time(plan.replay, d, max(3, repeats // 20)) / 20
    restore()
    out.append(("whole step, recorded plan", t))
    return s, out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dx", type=float, default=0.03)
    ap.add_argument("--dtype", default="float32")
    ap.add_argument("--pairing", default="classic", choices=["classic", "renormalised"])
    ap.add_argument("--repeats", type=int, default=100)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--skin", type=float, default=0.0, help="neighbour_skin of the solver (0: no neighbour list)")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    import platform

    import warp_sph
    warp_sph.base.config.init()
    if a.child:  # one thread count in this process: its rows as JSON on the last line
        s, rows = breakdown(a.dx, a.dtype, a.pairing, a.repeats, a.threads[0], a.skin)
        print(json.dumps({"rows": rows, "nf": s.nf, "n": s.n}))
        return
    res = {}
    for th in a.threads:  # each thread count in a fresh process (in one process the second count read ~40 % off)
        cmd = [sys.executable, os.path.abspath(__file__), "--child", "--threads", str(th), "--dx", str(a.dx),
               "--dtype", a.dtype, "--pairing", a.pairing, "--repeats", str(a.repeats), "--skin", str(a.skin)]
        out = json.loads(subprocess.run(cmd, capture_output=True, text=True, check=True).stdout.splitlines()[-1])
        res[th] = out["rows"]
    print(f"dam break 2-D dx = {a.dx}, {a.dtype}, {a.pairing} pairing, shifting off, neighbour_skin {a.skin:g}: "
          f"{out['nf']} fluid + "
          f"{out['n'] - out['nf']} wall particles; {platform.processor() or platform.machine()}, {os.cpu_count()} "
          f"logical CPUs; load {os.getloadavg()[0]:.2f}; median of {a.repeats} launches (ms)")
    names = [r[0] for r in res[a.threads[0]]]
    print("| pass | " + " | ".join(f"{th} thread{'s' if th > 1 else ''} (ms)" for th in a.threads) + " |")
    print("|---|" + "---|" * len(a.threads))
    for k, name in enumerate(names):
        print(f"| {name} | " + " | ".join(f"{res[th][k][1] * 1e3:.3f}" for th in a.threads) + " |")


if __name__ == "__main__":
    main()
