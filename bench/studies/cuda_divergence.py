"""Where do the two neighbour searches part on CUDA (bench/studies/cuda_determinism.py: a listed dam break differs
by ~6e-12 after 80 steps, a grid walk does not)? Runs the dam break to k steps for growing k under both searches and
prints, at the first k where anything differs, whether the list (counts, rows), the positions or the refill
counters differ.

    python bench/studies/cuda_divergence.py [--device cuda:0] [--steps 80]
"""

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))


def state(search, steps, device):
    import warp_sph
    from warp_sph.run import loop as loop_mod

    got = {}
    orig = loop_mod.RunLoop.__init__

    def init(self, solver, params, restart=None):
        got["solver"] = solver
        orig(self, solver, params, restart)

    loop_mod.RunLoop.__init__ = init
    try:
        r = warp_sph.simulate("dam_break", dx=0.1, t_end=10.0, max_steps=steps, neighbour_search=search,
                              device=device, diag_every=1)
    finally:
        loop_mod.RunLoop.__init__ = orig
    g = got["solver"].grid
    count = g.context.count.numpy().copy()
    nbr = g.context.nbr.numpy().copy()
    cap = int(g.context.cap)
    rows = [tuple(nbr[: min(c, cap), i]) if nbr.shape[0] == cap else tuple(nbr[i, : min(c, cap)])
            for i, c in enumerate(count)]
    return r, count, rows, int(g.rebuilds.numpy()[0]), cap


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--steps", type=int, default=80)
    a = ap.parse_args()
    os.environ["WARP_SPH_GRAPH"] = "0"
    for k in range(1, a.steps + 1):
        (ra, ca, wa, na, cap), (rb, cb, wb, nb, _) = state("hashgrid", k, a.device), state("cells", k, a.device)
        dx = max(float(np.abs(ra.fields[f] - rb.fields[f]).max()) for f in ra.fields)
        rows = [i for i in range(len(wa)) if wa[i] != wb[i]]
        same_sets = all(set(wa[i]) == set(wb[i]) for i in rows)
        if dx or rows or na != nb or not np.array_equal(ca, cb):
            print(f"step {k}: fields differ by {dx:.3e}; refills {na} / {nb}; counts equal {np.array_equal(ca, cb)}; "
                  f"{len(rows)} rows differ (same neighbour sets: {same_sets}); max count {ca.max()} of cap {cap}")
            for i in rows[:3]:
                print(f"    row {i}: hashgrid {wa[i]}\n            cells    {wb[i]}")
            return
    print(f"no difference in {a.steps} steps")


if __name__ == "__main__":
    main()
