"""Well-balancing over the Goutal bump for long runs: max |u| and the surface deviation after N steps, every
admissible flux operator, orders 1 and 2, immersed (H0 = 2, wb_x form) and emerged (H0 = 0.15, hydrostatic form)
bump, on the lattice and on jittered variable-h particles (45 % jitter, h +-30 %).

    python bench/validation/lake_at_rest.py                      # 1e5 steps per row, CPU, float64 (a few minutes on 2 cores)
    python bench/validation/lake_at_rest.py --steps 1000 --json out.json
    python bench/validation/lake_at_rest.py --bumps emerged --sets jittered --flux-functions hll   # HLL (hydrostatic form)

Each row runs with t_end far beyond what the steps reach, so max_steps ends it: the figure is after exactly
N steps. Round-off is the target (docs/validation.md): max |u| <= 1e-12 m/s.
"""

import argparse
import json
import time

FLUXES = ["conservative", "renormalised_conservative", "lacome", "lacome_consistent", "consistent_linear"]
SETS = {"lattice": dict(jitter=0.0, h_variation=0.0), "jittered": dict(jitter=0.45, h_variation=0.3)}
BUMPS = {"immersed": dict(H0=2.0), "emerged": dict(H0=0.15)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=100_000)
    ap.add_argument("--dx", type=float, default=0.1)
    ap.add_argument("--fluxes", nargs="+", default=FLUXES)
    ap.add_argument("--bumps", nargs="+", default=list(BUMPS), choices=list(BUMPS))
    ap.add_argument("--sets", nargs="+", default=list(SETS), choices=list(SETS))
    ap.add_argument("--flux-functions", nargs="+", default=["rusanov"], choices=["rusanov", "hll"],
                    help="numerical flux (hll runs in the hydrostatic form, also over the immersed bump)")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    import warp_sph

    rows = []
    print(f"{'bump':9s} {'set':9s} {'flux':26s} {'fn':7s} {'order':>5s} {'steps':>7s} {'max|u| [m/s]':>13s} "
          f"{'max|H-H0| [m]':>13s} {'wall [s]':>8s}")
    for bump in a.bumps:
        bkw = BUMPS[bump]
        for sname in a.sets:
            skw = SETS[sname]
            for flux, fn, order in ((f, fn, o) for f in a.fluxes for fn in a.flux_functions for o in (1, 2)):
                t0 = time.perf_counter()
                r = warp_sph.simulate("lake_at_rest", operators=flux, dx=a.dx, order=order, seed=1,
                                      t_end=1e9, max_steps=a.steps, flux_function=fn, **bkw, **skw)
                wall = time.perf_counter() - t0
                row = dict(bump=bump, set=sname, flux=flux, flux_function=fn, order=order, steps=r.steps,
                           status=r.status, form=r.summary.get("form"), muscl=r.summary.get("muscl"),
                           wall_s=wall, **r.errors)
                rows.append(row)
                print(f"{bump:9s} {sname:9s} {flux:26s} {fn:7s} {order:5d} {r.steps:7d} "
                      f"{r.errors['max_velocity']:13.3e} {r.errors['max_surface_deviation']:13.3e} {wall:8.2f}"
                      + ("" if r.status == "ok" else f"  {r.status}"))
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
