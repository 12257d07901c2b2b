"""Is a small dam break bit-reproducible on CUDA, run to run and between the two neighbour searches (issue #39:
the CPU gives identical fields for hashgrid and cells; an H200 did not)? Prints the largest field difference of
each pair of runs and the rows over the list's capacity.

    python bench/studies/cuda_determinism.py [--device cuda:0]
"""

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))


def run(search, **kw):
    import warp_sph

    r = warp_sph.simulate("dam_break", **{"dx": 0.1, "t_end": 10.0, "max_steps": 80, "neighbour_search": search, **kw})
    return r


def diff(a, b):
    return max(float(np.abs(a.fields[k] - b.fields[k]).max()) for k in a.fields)


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--device", default="cuda:0")
    a = ap.parse_args()
    for label, kw, env in (("list, graphs", {}, {}), ("list, eager", {}, {"WARP_SPH_GRAPH": "0"}),
                           ("grid walk", {"neighbour_skin": 0.0}, {}), ("list, steps 1", {"max_steps": 1}, {})):
        os.environ.update(env)
        h1, h2 = run("hashgrid", device=a.device, **kw), run("hashgrid", device=a.device, **kw)
        c1, c2 = run("cells", device=a.device, **kw), run("cells", device=a.device, **kw)
        for k in env:
            os.environ.pop(k)
        over = (h1.summary.get("neighbour_list") or {}).get("rows_over_capacity")
        print(f"{label:14s} hashgrid run-to-run {diff(h1, h2):.3e}  cells run-to-run {diff(c1, c2):.3e}  "
              f"hashgrid-cells {diff(h1, c1):.3e}  rows over capacity {over}", flush=True)


if __name__ == "__main__":
    main()
