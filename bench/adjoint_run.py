"""Cost of a differentiable run: the backward sweep (recomputation on a tape + adjoint) against the forward sweep,
and both against the plain forward run (simulate), per checkpoint interval; memory per interval.

    python bench/adjoint_run.py [--case bump_subcritical|taylor_green] [--dx ...] [--steps 100] [--order 1]
                                [--k 1 10 100] [--device cpu]

bump_subcritical (shallow water, fixed particles) from a moving start (q = 4.42), the loss reading the final depth,
gradient with respect to depth, bed and g; taylor_green (wcsph, moving particles: the geometry on the tape at every
evaluation) with the scheme's defaults, the loss reading the final velocity, gradient with respect to every input
(velocity, positions, density, nu, c0, alpha, delta, h_factor). dt is fixed (half the first adaptive one), float64.
Times are the minimum of --repeat runs (kernels compiled beforehand); "simulate" is the plain forward run of the
same steps (graph-replayed, split launches), set-up included.
"""

import argparse
import time

import numpy as np
import warp as wp

import warp_sph
from warp_sph import gradient_of_run


def _bump(dx):
    n = int(round(25.0 / dx))
    loss = lambda f, m: (float(f["depth"] @ f["depth"]), {"depth": 2 * f["depth"]})  # noqa: E731
    return n, dict(dx=dx, initial={"discharge": np.full(n, 4.42)}), loss, ("depth", "bed", "g")


def _taylor_green(dx):
    n = int(round(1.0 / dx)) ** 2

    def loss(f, m):
        u = f["velocity"]
        return 0.5 * float((u * u).sum()), {"velocity": u}

    return n, dict(dx=dx), loss, None


CASES = {"bump_subcritical": (_bump, [0.25, 0.05]), "taylor_green": (_taylor_green, [1.0 / 16, 1.0 / 32])}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--case", choices=sorted(CASES), default="bump_subcritical")
    ap.add_argument("--dx", type=float, nargs="+")
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--order", type=int, default=1, help="shallow water: 1 or 2")
    ap.add_argument("--k", type=int, nargs="+", default=[1, 10, 100])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--device", default="cpu")
    args = ap.parse_args(argv)
    make, dxs = CASES[args.case]
    extra = {"order": args.order} if args.case == "bump_subcritical" else {}
    print(f"device: {wp.get_device(args.device).name} ({args.device}), Warp {wp.config.version}; {args.case}"
          + (f", order {args.order}" if extra else "") + f", {args.steps} steps, float64")
    print(f"{'particles':>9s} {'k':>5s} {'simulate':>9s} {'forward':>9s} {'backward':>9s} {'bwd/fwd':>8s} "
          f"{'bwd/sim':>8s} {'checkpoints':>12s} {'window':>10s}")
    for dx in args.dx or dxs:
        n, kw, loss, wrt = make(dx)
        ini = kw.pop("initial", None)
        kw.update(dtype="float64", device=args.device, **extra)
        dt = 0.5 * gradient_of_run(args.case, loss, wrt=(), steps=1, initial=ini, **kw).dt[0]
        warp_sph.simulate(args.case, max_steps=args.steps, dt_max=dt, **kw)
        sim = float("inf")
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            warp_sph.simulate(args.case, max_steps=args.steps, dt_max=dt, diag_every=args.steps, **kw)
            wp.synchronize_device(args.device)
            sim = min(sim, time.perf_counter() - t0)
        for k in args.k:
            k = min(k, args.steps)
            best = None
            for _ in range(args.repeat):
                r = gradient_of_run(args.case, loss, wrt=wrt, steps=args.steps, checkpoint_every=k, dt=dt,
                                       initial=ini, **kw)
                if best is None or r.seconds["forward"] + r.seconds["backward"] < \
                        best.seconds["forward"] + best.seconds["backward"]:
                    best = r
            fw, bw = best.seconds["forward"], best.seconds["backward"]
            print(f"{n:9d} {k:5d} {1e3 * sim:7.1f}ms {1e3 * fw:7.1f}ms {1e3 * bw:7.1f}ms {bw / fw:8.2f} "
                  f"{bw / sim:8.2f} {best.memory['checkpoint_bytes'] / 1e3:10.1f}kB "
                  f"{best.memory['window_bytes'] / 1e3:8.1f}kB", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
