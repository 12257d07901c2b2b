"""What the consistent weak operator (lacome_consistent, docs/theory.md §2.7) buys and costs inside both schemes,
against the other admissible operators on the same cases: the primary error of each case and the wall time of
the run (compile time excluded: every kernel is built by a warm-up run first).

    python bench/validation/consistent.py                    # both schemes, CPU, float64 (a few minutes on 2 cores)
    python bench/validation/consistent.py --scheme shallow_water --json out.json

Shallow water (flux slot): Stoker on jittered variable-h particles (30 % jitter, h +-30 %, order 2) and on the
lattice, the Goutal bump (subcritical discharge, transcritical shock position). WCSPH (divergence /
pressure-gradient pairs): Taylor-Green at two resolutions, Poiseuille, the dam break through the impact on the
far wall (front against Martin & Moyce up to T = 3; run to T = 4.5).
"""

import argparse
import json
import math
import time

SW_OPS = ["conservative", "renormalised_conservative", "lacome", "lacome_consistent"]
PAIRS = {"classic/conservative": {"divergence": "classic", "pressure_gradient": "conservative"},
         "renormalised/renormalised_conservative": {"divergence": "renormalised",
                                                    "pressure_gradient": "renormalised_conservative"},
         "lacome_strong/lacome": {"divergence": "lacome_strong", "pressure_gradient": "lacome"},
         "lacome_consistent_strong/lacome_consistent": {"divergence": "lacome_consistent_strong",
                                                        "pressure_gradient": "lacome_consistent"}}

SW_CASES = [("stoker jittered", "stoker", dict(jitter=0.3, h_variation=0.3, order=2), (0.05, 0.025, 0.0125)),
            ("stoker lattice", "stoker", dict(order=2), (0.05, 0.025, 0.0125)),
            ("bump_subcritical", "bump_subcritical", {}, (0.1,)),
            ("bump_shock", "bump_shock", dict(order=2), (0.1, 0.05))]
WC_CASES = [("taylor_green", "taylor_green", dict(t_end=0.5), (1 / 16, 1 / 32)),
            ("poiseuille", "poiseuille", dict(t_end=0.3), (0.05,)),
            ("dam_break", "dam_break", dict(t_end=4.5 / math.sqrt(2 * 9.81)), (0.05,))]


def run_rows(cases, operators, slot_of):
    import warp_sph

    rows = []
    for label, case, kw, dxs in cases:
        for name, ops in operators.items():
            warp_sph.simulate(case, operators=slot_of(ops), dx=dxs[0], **{**kw, "t_end": 1e-9, "max_steps": 1})
            for dx in dxs:
                t0 = time.perf_counter()
                r = warp_sph.simulate(case, operators=slot_of(ops), dx=dx, **kw)
                wall = time.perf_counter() - t0
                primary = warp_sph.get_case(case).primary_error
                row = dict(case=label, operators=name, dx=dx, status=r.status, steps=r.steps, wall_s=wall,
                           primary=primary, error=r.errors.get(primary), errors=r.errors, measures=r.measures)
                rows.append(row)
                err = "-" if row["error"] is None else f"{row['error']:.3e}"
                print(f"{label:18s} {name:44s} dx={dx:<8.4g} {r.status:7s} {primary}={err:>10s} "
                      f"steps={r.steps:<6d} wall={wall:7.2f}s", flush=True)
    return rows


def orders(rows):
    """Observed order of the primary error per (case, operators) over its resolutions."""
    out = {}
    for r in rows:
        out.setdefault((r["case"], r["operators"]), []).append((r["dx"], r["error"]))
    res = {}
    for k, v in out.items():
        if len(v) > 1 and all(e and e > 0 for _, e in v):
            (d0, e0), (d1, e1) = v[0], v[-1]
            res[k] = math.log(e0 / e1) / math.log(d0 / d1)
    return res


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scheme", choices=["shallow_water", "wcsph", "both"], default="both")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    import warp as wp

    import warp_sph

    warp_sph.base.config.init()
    wp.set_device(args.device)
    print(f"warp {wp.__version__}; device {args.device}: {wp.get_device(args.device).name}; float64")
    rows = []
    if args.scheme in ("shallow_water", "both"):
        rows += run_rows(SW_CASES, {o: o for o in SW_OPS}, lambda o: {"flux": o})
    if args.scheme in ("wcsph", "both"):
        rows += run_rows(WC_CASES, PAIRS, lambda o: o)
    print("\nobserved orders of the primary error (first to last resolution):")
    for (case, ops), p in orders(rows).items():
        print(f"  {case:18s} {ops:44s} {p:6.2f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1, default=float)


if __name__ == "__main__":
    main()
