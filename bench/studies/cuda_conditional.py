"""A/B of the neighbour list's conditional refill on CUDA (issue #14): the dam break with the list (skin 0.15),
once with the grid build and list fill as a conditional node of each captured chunk (run only when the list is
stale: WARP_SPH_CUDA_CONDITIONAL=1) and once with both launched every step (=0, the default), interleaved, on the
same set; the final fields are compared bit for bit (the pairs and their order do not depend on it while no row
overflows the list's capacity).

    python bench/studies/cuda_conditional.py [--n 4e6] [--steps 200] [--repeats 2]
"""

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # bench/
import targets  # noqa: E402  (the dam break of the GPU targets)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=float, default=4e6, help="fluid particles")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--dtype", default="float32")
    a = ap.parse_args()
    import warp as wp

    import warp_sph

    warp_sph.base.config.init()
    print(f"{wp.get_device(a.device).name}; conditional graph nodes supported: {wp.is_conditional_graph_supported()}")
    targets.SKIN = 0.15
    dx = (2.0 / a.n) ** 0.5
    results, times = {}, {"1": [], "0": []}
    for _ in range(a.repeats):
        for flag in ("1", "0"):
            os.environ["WARP_SPH_CUDA_CONDITIONAL"] = flag
            r, rate = targets._dam_break(a.device, dx, a.steps, a.dtype, False)
            total = r.particles + r.summary["wall_particles"]
            times[flag].append(total / rate)
            results[flag] = r
            print(f"conditional={flag}: {total / rate * 1e3:.3f} ms per step ({total} particles, {r.steps} steps, "
                  f"status {r.status}, list {r.summary.get('neighbour_list')})", flush=True)
    same = all(np.array_equal(results["1"].fields[k], results["0"].fields[k]) for k in results["1"].fields)
    best = {k: min(v) for k, v in times.items()}
    print(f"best step: conditional {best['1'] * 1e3:.3f} ms, every step {best['0'] * 1e3:.3f} ms "
          f"({best['0'] / best['1']:.3f}x); final fields bit-identical: {same}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
