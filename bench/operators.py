"""Operator throughput: neighbour pairs per second and particles per second for every registered operator,
2-D and 3-D, float32 and float64, with cold and warm compile times. Prints a table (and --json).

    python bench/operators.py                         # 1e5 particles, cpu (and cuda where present)
    python bench/operators.py --devices cuda --n 1e5 4e6

Cold compile = this process building the module into an empty kernel cache (a fresh temporary directory
unless --cache-dir is given); warm = loading the same module back from that cache. Timed passes exclude
compilation, follow two warm-up launches and synchronise the device before reading the clock; the figure is
the median of --repeats launches. The correction matrix (renormalised variants) and grad h (Lacome) are
computed once per set and timed separately as 'prep'.
"""

import argparse
import os
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _timing import median_time, write_rows  # noqa: E402  (the timer every benchmark shares)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=float, nargs="+", default=[1e5], help="particle counts (default 1e5)")
    ap.add_argument("--dims", type=int, nargs="+", default=[2, 3])
    ap.add_argument("--dtypes", nargs="+", default=["float32", "float64"])
    ap.add_argument("--devices", nargs="+", default=None, help="default: cpu and cuda:0 if present")
    ap.add_argument("--operators", nargs="+", default=None)
    ap.add_argument("--kernel", default="wendland_c2")
    ap.add_argument("--h-factor", type=float, default=1.3)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--cache-dir", default=None, help="kernel cache (default: a fresh temp dir -> cold compiles)")
    ap.add_argument("--json", default=None, help="also write the rows to this JSON file")
    args = ap.parse_args()

    import warp as wp

    wp.config.kernel_cache_dir = args.cache_dir or tempfile.mkdtemp(prefix="warp_sph_bench_cache_")
    import numpy as np

    import warp_sph
    from warp_sph.neighbours import scale_points_kernel

    warp_sph.base.config.init()
    devices = args.devices or (["cpu"] + (["cuda:0"] if wp.is_cuda_available() else []))
    ops = args.operators or warp_sph.operator_names()
    print(f"warp {wp.__version__}, warp-sph {warp_sph.__version__}, kernel {args.kernel}, h = {args.h_factor} dx, "
          f"jittered lattice (0.1 dx), periodic; cache {wp.config.kernel_cache_dir}")
    for d in devices:
        print(f"device {d}: {wp.get_device(d).name}")
    rows = []
    for device in devices:
        # the first module of a process builds Warp's precompiled header: report it apart
        t0 = time.perf_counter()
        wp.load_module(scale_points_kernel("float32").module, device=device)
        print(f"[{device}] first-module overhead (precompiled header, runtime): {time.perf_counter() - t0:.2f} s")
        for n_target in args.n:
            for dim in args.dims:
                m = int(round(n_target ** (1.0 / dim)))
                for dtype in args.dtypes:
                    p = warp_sph.jittered_lattice(m, dim, jitter=0.1, seed=0, h_factor=args.h_factor)
                    t0 = time.perf_counter()
                    ev = warp_sph.Evaluator(p, args.kernel, dtype, device)
                    wp.synchronize_device(device)
                    setup = time.perf_counter() - t0
                    pairs = int(ev.pair_counts().astype(np.int64).sum())
                    f = ev.device_values(np.sin(p.positions[:, 0]))
                    out = ev.output(1)
                    compile_s = {}
                    for op in ops:  # compile every operator first, so that no prep step compiles one early
                        k = ev.kernel_for(op)
                        t0 = time.perf_counter()
                        wp.load_module(k.module, device=device)
                        cold = time.perf_counter() - t0
                        k.module.unload()
                        t0 = time.perf_counter()
                        wp.load_module(k.module, device=device)
                        compile_s[op] = (cold, time.perf_counter() - t0)
                    for op in ops:
                        spec = warp_sph.operator_info(op)
                        cold, warm = compile_s[op]
                        prep = 0.0
                        for attempt in range(2):  # the first builds (and compiles) the ingredients
                            ev.clear()
                            wp.synchronize_device(device)
                            t0 = time.perf_counter()
                            if spec.needs_correction:
                                ev.correction(spec.pair_gradient, spec.needs_grad_h)
                            if spec.needs_grad_h:
                                ev.grad_h()
                            wp.synchronize_device(device)
                            prep = time.perf_counter() - t0
                        t = median_time(lambda: ev.launch(op, f, out), device, args.repeats)
                        row = dict(device=device, device_name=wp.get_device(device).name, dim=dim, dtype=dtype,
                                   operator=op, particles=ev.n, pairs=pairs, pairs_per_particle=pairs / ev.n,
                                   pass_s=t, pairs_per_s=pairs / t, particles_per_s=ev.n / t,
                                   compile_cold_s=cold, compile_warm_s=warm, prep_s=prep, setup_s=setup)
                        rows.append(row)
                        print(f"[{device}] {dim}-D {dtype:7s} {op:26s} N={ev.n:8d} pairs/N={pairs / ev.n:5.1f} "
                              f"pass {t * 1e3:9.3f} ms  {pairs / t:9.3e} pairs/s  {ev.n / t:9.3e} particles/s  "
                              f"compile cold {cold:5.2f} s warm {warm * 1e3:6.1f} ms  prep {prep * 1e3:8.2f} ms",
                              flush=True)
    write_rows(args.json, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
