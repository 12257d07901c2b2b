"""Which part of the neighbour list's refill a CUDA conditional graph node accepts (issue #14): the A/B of
bench/studies/cuda_conditional.py failed on an H200 at graph instantiation ("invalid argument" in
wp_cuda_graph_create_exec) with the grid build and the list fill in one wp.capture_if body. Here each piece is
captured alone in a conditional body, instantiated and replayed: a plain kernel, Warp's HashGrid.build (the
piece that failed on the H200 of 2026-12-24, which is why the library's grid is now its own), the library's
gated cell build, the list fill, and the whole refill.

    python bench/studies/conditional_probe.py [--n 100000]
"""

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))  # the repository


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=100_000)
    ap.add_argument("--device", default="cuda:0")
    a = ap.parse_args()
    import warp as wp

    import warp_sph
    from warp_sph.neighbours.nlist import NeighbourGrid

    warp_sph.base.config.init()
    dev = wp.get_device(a.device)
    print(f"{dev.name}; conditional graph nodes supported: {wp.is_conditional_graph_supported()}; "
          f"warp {wp.__version__}")
    rng = np.random.default_rng(0)
    side = int(round(a.n ** 0.5))
    dx = 1.0 / side
    g = np.stack(np.meshgrid((np.arange(side) + 0.5) * dx, (np.arange(side) + 0.5) * dx, indexing="ij"), -1)
    pts = np.zeros((side * side, 3))
    pts[:, :2] = g.reshape(-1, 2) + 0.1 * dx * rng.uniform(-1, 1, (side * side, 2))
    x = wp.array(pts, dtype=wp.vec3f, device=dev)
    grid = NeighbourGrid(x, 2, 2.6 * dx, 2.0, [[0, 1], [0, 1]], (True, True), "float32", a.device, skin=0.15)
    flag = wp.ones(1, dtype=wp.int32, device=dev)
    hg = wp.HashGrid(*grid.dims, device=dev)

    @wp.kernel
    def bump(a_: wp.array(dtype=wp.int32)):
        a_[0] = a_[0] + 1

    counter = wp.zeros(1, dtype=wp.int32, device=dev)
    pieces = {
        "plain kernel": lambda: wp.launch(bump, dim=1, inputs=[counter], device=dev),
        "HashGrid.build": lambda: hg.build(x, grid.radius),
        "cell build": lambda: grid._build_grid(x, flag),
        "list fill": lambda: grid._fill(x),
        "whole refill": lambda: grid._refill(x),
    }
    for name, fn in pieces.items():
        fn()  # eager once (module loads, sizes)
        wp.synchronize_device(dev)
        try:
            with wp.ScopedCapture(device=dev, force_module_load=False) as cap:
                wp.capture_if(flag, on_true=fn)
            wp.capture_launch(cap.graph)
            wp.synchronize_device(dev)
            print(f"  {name:16s} ok")
        except Exception as e:  # noqa: BLE001 - the probe reports every failure and goes on
            print(f"  {name:16s} FAILED: {type(e).__name__}: {str(e)[:200]}")
            wp.synchronize_device(dev)
    return 0


if __name__ == "__main__":
    sys.exit(main())
