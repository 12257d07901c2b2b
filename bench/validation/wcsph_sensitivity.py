"""Taylor-Green at one resolution against the sound speed and the initial disorder, for the wcsph pairings:
does the error depend on c0 (it must not, beyond the compressibility O(Ma^2)) or on a jittered start?

    python bench/validation/wcsph_sensitivity.py                       # dx 0.02, t = 1, c0 = 10, 20, 40 U, jitter 0 / 0.2
    python bench/validation/wcsph_sensitivity.py --dx 0.04 --variants renormalised
"""

import argparse
import time

VARIANTS = {
    "classic/conservative": {"divergence": "classic", "pressure_gradient": "conservative"},
    "renormalised": {"divergence": "renormalised", "pressure_gradient": "renormalised_conservative"},
}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dx", type=float, default=0.02)
    ap.add_argument("--t-end", type=float, default=1.0)
    ap.add_argument("--c0", type=float, nargs="+", default=[10.0, 20.0, 40.0])
    ap.add_argument("--jitter", type=float, nargs="+", default=[0.0, 0.2])
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    a = ap.parse_args(argv)
    import warp as wp
    import warp_sph

    print(f"device: {wp.get_device().name}, float64, taylor_green dx = {a.dx}, t = {a.t_end}")
    print(f"{'pairing':22s} {'c0':>5s} {'jitter':>6s} {'vel_l1_vec':>10s} {'vel_l1':>8s} {'vel_linf':>8s} "
          f"{'KE err':>8s} {'KE rate':>8s} {'steps':>6s} {'wall':>7s} status")
    for v in a.variants:
        for c0 in a.c0:
            for j in a.jitter:
                t0 = time.perf_counter()
                r = warp_sph.simulate("taylor_green", operators=VARIANTS[v], dx=a.dx, t_end=a.t_end, c0=c0,
                                      jitter=j, seed=1)
                e = r.errors
                print(f"{v:22s} {c0:5.0f} {j:6.2f} {e['velocity_l1_vector']:10.4f} {e['velocity_l1']:8.4f} "
                      f"{e['velocity_linf']:8.4f} {e['kinetic_energy_error']:8.4f} {e['ke_decay_rate_error']:8.4f} "
                      f"{r.steps:6d} {time.perf_counter() - t0:7.1f} {r.status}", flush=True)


if __name__ == "__main__":
    main()
