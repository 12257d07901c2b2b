"""WCSPH throughput on the 2-D dam break: particle-steps per second at several resolutions, float32 and float64,
cpu and (where present) cuda. A comparison with PySPH is measured side by side by bench/pysph_side_by_side.py
(both codes in the same run, on the same machine); this script measures warp-sph only.

    python bench/wcsph.py                          # dx = 0.03 (PySPH's set-up), 0.015, cpu, to t = 0.1
    python bench/wcsph.py --devices cuda --dx 0.004 0.002 0.001 --t-end 0.02

The set-up is the case's dam break (column 1 x 2 in a 4 x 4 tank, Wendland C2, h = 1.3 dx, alpha = 0.1, the
case's delta-SPH diffusion; shifting off unless --shifting), three wall layers; the table counts fluid
particle-steps and, beside them, fluid and walls (the count PySPH uses). Compile time is reported apart and
excluded from the rate.
"""

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _timing import write_rows  # noqa: E402  (the timer every benchmark shares)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dx", type=float, nargs="+", default=[0.03, 0.015])
    ap.add_argument("--t-end", type=float, default=0.1)
    ap.add_argument("--dtypes", nargs="+", default=["float32", "float64"])
    ap.add_argument("--devices", nargs="+", default=None)
    ap.add_argument("--integrator", default="verlet")
    ap.add_argument("--shifting", action="store_true",
                    help="the case's delta+ shifting on (its default since 2026-12-18; off here, as in the figures "
                         "measured before and in the peers' runs)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    import warp as wp

    import warp_sph

    warp_sph.base.config.init()
    devices = args.devices or (["cpu"] + (["cuda:0"] if wp.is_cuda_available() else []))
    rows = []
    print(f"warp {wp.__version__}; dam break 2-D, Wendland C2, h = 1.3 dx, {args.integrator}, to t = {args.t_end}")
    for device in devices:
        print(f"device {device}: {wp.get_device(device).name}")
        for dtype in args.dtypes:
            for dx in args.dx:
                warp_sph.simulate("dam_break", dx=dx, t_end=2e-4, dtype=dtype, device=device,
                                  shifting=args.shifting)  # compile / warm up
                t0 = time.perf_counter()
                r = warp_sph.simulate("dam_break", dx=dx, t_end=args.t_end, dtype=dtype, device=device,
                                      integrator=args.integrator, shifting=args.shifting)
                wall = time.perf_counter() - t0
                total = r.particles + r.summary["wall_particles"]
                row = dict(device=device, dtype=dtype, dx=dx, fluid=r.particles, with_walls=total, steps=r.steps,
                           status=r.status, particle_steps_per_s=r.particle_steps_per_s,
                           all_particle_steps_per_s=r.particle_steps_per_s * total / r.particles,
                           wall_s=wall, compile_s=r.compile_time_s)
                rows.append(row)
                print(f"[{device}] {dtype:7s} dx={dx:<7g} fluid {r.particles:8d} (+walls {total:8d}) steps {r.steps:6d}"
                      f" {r.status:6s} {r.particle_steps_per_s:9.3e} fluid particle-steps/s "
                      f"({row['all_particle_steps_per_s']:9.3e} counting walls)  wall {wall:7.2f} s", flush=True)
    print("PySPH: not measured here; bench/pysph_side_by_side.py runs both codes side by side")
    write_rows(args.json, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
