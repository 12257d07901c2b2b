"""Where a dam-break step goes on CUDA (issue #14): every kernel and copy of `steps` eager steps, timed on the device
by Warp's activity timing (wp.timing_begin / timing_end: CUDA events around each launch, so the launch gaps of an
eager step are not counted), summed per activity name and divided by the steps; against the step of the run loop
(captured graphs) from bench/targets.py's dam break at the same size. The solver is the targets' (classic /
conservative, shifting off, neighbour_skin 0.15 unless --skin) after `warmup` steps.

    python bench/studies/gpu_step_profile.py [--n 4e6] [--steps 50] [--warmup 100] [--skin 0.15]
"""

import argparse
import collections
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # bench/
import targets  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=float, default=4e6, help="fluid particles")
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--warmup", type=int, default=100)
    ap.add_argument("--skin", type=float, default=0.15)
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--dtype", default="float32")
    a = ap.parse_args()
    import warp as wp

    import warp_sph

    warp_sph.base.config.init()
    case, dx, extra = targets.dam_break_set(a.n)
    s = warp_sph.build_solver(case, dx=dx, dtype=a.dtype, device=a.device, operators=targets.PAIRING,
                              shifting=False, t_end=10.0, neighbour_skin=a.skin, **extra)
    for _ in range(a.warmup):
        s.step()
    wp.synchronize_device(a.device)
    wp.timing_begin(cuda_filter=wp.TIMING_ALL)
    for _ in range(a.steps):
        s.step()
    res = wp.timing_end()
    per = collections.defaultdict(lambda: [0.0, 0])
    for r in res:
        per[r.name][0] += r.elapsed
        per[r.name][1] += 1
    total = sum(v[0] for v in per.values())
    print(f"{wp.get_device(a.device).name}, {s.n} particles ({s.nf} fluid), skin {a.skin}, {a.steps} eager steps "
          f"after {a.warmup}; device time per step {total / a.steps:.3f} ms over {len(res) / a.steps:.0f} "
          f"activities")
    for name, (ms, k) in sorted(per.items(), key=lambda kv: -kv[1][0]):
        print(f"  {ms / a.steps:8.4f} ms  {100 * ms / total:5.1f} %  {k / a.steps:5.2f}/step  {name}")
    print("list:", s.grid.list_summary())
    return 0


if __name__ == "__main__":
    sys.exit(main())
