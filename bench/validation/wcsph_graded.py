"""Taylor-Green on graded (variable-resolution) particles: does every admissible pairing run to t = 1 at spacing
ratios 2, 3 and 4, and with which error? (issue 11, item 5)

    python bench/validation/wcsph_graded.py                 # dx = 1/32, ratios 2 3 4, t = 1, CPU float64
    python bench/validation/wcsph_graded.py --dx 0.0625 --ratios 2
"""

import argparse
import time

PAIRINGS = {
    "renormalised (default)": {},
    "classic/conservative": {"divergence": "classic", "pressure_gradient": "conservative"},
    "lacome_strong/lacome": {"divergence": "lacome_strong", "pressure_gradient": "lacome"},
}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dx", type=float, default=1 / 32)
    ap.add_argument("--ratios", type=float, nargs="+", default=[2.0, 3.0, 4.0])
    ap.add_argument("--t-end", type=float, default=1.0)
    a = ap.parse_args(argv)
    import warp as wp
    import warp_sph

    print(f"device: {wp.get_device().name}, float64, taylor_green graded, dx = {a.dx:g}, t = {a.t_end}")
    print(f"{'pairing':24s} {'ratio':>5s} {'status':>7s} {'t reached':>9s} {'vel_l1_vec':>10s} {'KE err':>8s} "
          f"{'wall':>6s}  failure")
    for label, ops in PAIRINGS.items():
        for ratio in a.ratios:
            t0 = time.perf_counter()
            r = warp_sph.simulate("taylor_green", operators=ops, dx=a.dx, t_end=a.t_end, graded=ratio)
            e = r.errors
            f = r.failure if isinstance(r.failure, dict) else {}
            print(f"{label:24s} {ratio:5.1f} {r.status:>7s} {r.time:9.3f} {e.get('velocity_l1_vector', float('nan')):10.4f} "
                  f"{e.get('kinetic_energy_error', float('nan')):8.4f} {time.perf_counter() - t0:6.1f}  "
                  + (f"step {f.get('step')} {f.get('field')}: {f.get('reason')}" if f else ""), flush=True)


if __name__ == "__main__":
    main()
