"""Issue 18's extruded 3-D cases under refinement, both schemes, with the 2-D cases they extrude beside them.

Runs, in order, each (case, scheme, dx) of the plan below and prints one JSON line per run (the case's errors and
measures, steps, run time, particles); a run is skipped once the elapsed time passes --budget-s, so a device call's
deadline loses only the runs not started. Plan gpu runs every case at its defaults (the 2-D and the 3-D dam break
both shift); plan cpu reproduces the unshifted CPU runs of 2026-12-24 (docs/cases-3d.md).

    python bench/validation/cases3d_runs.py --device cuda --budget-s 300 [--json out.jsonl] [--plan gpu|cpu] [--start N] [--first N] [--tiny]
    python bench/validation/cases3d_runs.py --table out.jsonl [more.jsonl ...]    # the markdown tables of stored runs

The tables: the dam break per (scheme, dx), 3-D beside 2-D (fronts and water depths at the left wall / a at T = 1, 2,
3, their largest 3-D - 2-D difference, fluid centres through the walls), the observed order of the fronts' and depths'
changes over each dx, dx/2, dx/4 triple (log2 of the ratio of successive changes: no reference needed); the tank at
rest's pressure_l2 per dx with its order against the next larger dx (an exact reference: an error order).
"""

import argparse
import json
import math
import time

#: (case, scheme, dx, extra parameters), each 3-D run before its 2-D one, in the order a short device call wants;
#: --tiny runs each at dx 1/16 for 3 steps
W = {"w": 0.24}  # one periodic width for every dx (6 layers at 0.04, 24 at 0.01), the CPU table's
PLANS = {
    # both cases at their defaults (shifting on since the 3-D leak, docs/cases-3d.md): the dam break's refinement
    # for both schemes, the tank at rest beside its 2-D case, then the largest sizes, then the unshifted 3-D run at
    # dx 0.02 (does the leak of dx 0.03 persist?)
    "gpu": [(c, s, d, W if c == "dam_break_3d" else {}) for s, ds in (("wcsph", (0.04, 0.03, 0.02)),
                                                                     ("sph_ale", (0.04, 0.03, 0.02)))
            for d in ds for c in ("dam_break_3d", "dam_break")] +
           [(c, s, d, {}) for d in (0.05, 0.025) for s in ("wcsph", "sph_ale")
            for c in ("hydrostatic_3d", "hydrostatic")] +
           [("dam_break_3d", "wcsph", 0.01, W), ("dam_break", "wcsph", 0.01, {}),
            ("hydrostatic_3d", "wcsph", 0.0125, {}), ("hydrostatic", "wcsph", 0.0125, {}),
            ("dam_break_3d", "wcsph", 0.02, {**W, "shifting": False}),
            ("dam_break_3d", "sph_ale", 0.01, W), ("dam_break", "sph_ale", 0.01, {})],
    # what two CPU cores do in about an hour (dam_break_3d at dx 0.04 took 178 s with wcsph): the dam break's
    # refinement, both schemes, beside the 2-D runs, without shifting in the 3-D case and the 2-D wcsph one (as
    # bench/results/2026-12-24-cpu-s4/ ran, before the 3-D case shifted by default)
    "cpu": [(c, s, d, {"shifting": False} if (c, s) == ("dam_break", "wcsph") else
             {**W, "shifting": False} if c == "dam_break_3d" else {})
            for d in (0.04, 0.03, 0.02) for s in ("wcsph", "sph_ale") for c in ("dam_break_3d", "dam_break")
            if not (s == "sph_ale" and d == 0.02)]}


def _fmt(x, nd=3):
    return "–" if x is None else f"{x:.{nd}f}"


def _count(n):
    return f"{n:,}".replace(",", " ")  # 480 000


def _order(e_coarse, e_fine, ratio):
    if not (e_coarse > 0 and e_fine > 0):
        return None
    return math.log(e_coarse / e_fine) / math.log(ratio)


def tables(paths):
    """The markdown tables of the stored runs (the last record of each (case, scheme, dx, params) wins)."""
    recs = {}
    for path in paths:
        for line in open(path):
            r = json.loads(line)
            if "errors" in r:
                recs[(r["case"], r["scheme"], r["dx"], json.dumps(r.get("params", {}), sort_keys=True))] = r
    # the water depth at the wall, not the column's highest centre (height_Tk counts detached drops: at dx 0.01 the
    # shifted 3-D run's height at T = 3 is 1.71 a, its depth 1.09 a)
    Q = [f"{q}_T{k}" for q in ("front", "depth") for k in (1, 2, 3)]
    print("| scheme | case | dx / a | particles (walls) | steps | run s | front_edge_error | front T = 1 / 2 / 3 | "
          "depth T = 1 / 2 / 3 | max 3-D − 2-D front / depth | penetrated (excursion) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    dam = sorted((k for k in recs if k[0].startswith("dam_break")), key=lambda k: (k[1], k[3], -k[2], k[0] == "dam_break"))
    for key in dam:
        case, scheme, dx, par = key
        r, m = recs[key], recs[key]["measures"]
        diff = ""
        opts = {k: v for k, v in json.loads(par).items() if k != "w"}
        two = recs.get(("dam_break", scheme, dx, json.dumps(opts, sort_keys=True)))  # the 2-D run, same options
        if case == "dam_break_3d" and two is not None:
            d = [abs(m[q] - two["measures"][q]) for q in Q]
            diff = f"{max(d[:3]):.3f} / {max(d[3:]):.3f}"
        exc = f" ({m['excursion']:.2f} dx)" if "excursion" in m else ""
        label = ", ".join([scheme] + [f"`{k}={json.dumps(v)}`" for k, v in opts.items()])
        print(f"| {label} | {case} | {dx:g} | {_count(r['particles'])} ({_count(r['walls'])}) | {r['steps']} | "
              f"{r['run_time_s']:.0f} | {_fmt(r['errors']['front_edge_error'])} | "
              f"{' / '.join(_fmt(m[q]) for q in Q[:3])} | "
              f"{' / '.join(_fmt(m[q]) for q in Q[3:])} | {diff} | {m['penetrated']:.0f}{exc} |")
    print()
    print("Observed order of the changes (log2 |q(dx) − q(dx/2)| / |q(dx/2) − q(dx/4)|), each quantity at "
          "T = 1, 2, 3:")
    print()
    for (case, scheme, dx, par), r in sorted(recs.items()):
        if not case.startswith("dam_break"):
            continue
        chain = [next((v for k, v in recs.items() if k[:2] == (case, scheme) and k[3] == par
                       and abs(k[2] - dx / f) < 1e-9), None) for f in (2, 4)]
        if None in chain:
            continue
        a, b, c = r["measures"], chain[0]["measures"], chain[1]["measures"]
        cells = []
        for q in Q:
            d1, d2 = b[q] - a[q], c[q] - b[q]
            p = _order(abs(d1), abs(d2), 2.0)
            cells.append(f"{q}: {d1:+.4f}, {d2:+.4f} ({'–' if p is None else f'{p:.2f}'})")
        print(f"* {scheme} {case} dx {dx:g} / {dx / 2:g} / {dx / 4:g}: " + "; ".join(cells))
    print()
    print("| scheme | case | dx | particles (walls) | steps | run s | pressure_l2 (order) | max_velocity |")
    print("|---|---|---|---|---|---|---|---|")
    hs = sorted((k for k in recs if k[0].startswith("hydrostatic")), key=lambda k: (k[1], k[0], -k[2]))
    for i, key in enumerate(hs):
        r = recs[key]
        prev = hs[i - 1] if i and hs[i - 1][:2] == key[:2] else None
        p = None if prev is None else _order(recs[prev]["errors"]["pressure_l2"], r["errors"]["pressure_l2"],
                                             prev[2] / key[2])
        print(f"| {key[1]} | {key[0]} | {key[2]:g} | {_count(r['particles'])} ({_count(r['walls'])}) | {r['steps']} | "
              f"{r['run_time_s']:.0f} | {r['errors']['pressure_l2']:.5f} ({'–' if p is None else f'{p:.2f}'}) | "
              f"{r['errors']['max_velocity']:.2e} |")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--budget-s", type=float, default=300.0)
    ap.add_argument("--json", default=None)
    ap.add_argument("--plan", choices=sorted(PLANS), default="gpu")
    ap.add_argument("--first", type=int, default=None, help="run the first N of the plan only")
    ap.add_argument("--start", type=int, default=0, help="skip the first N of the plan (done by an earlier call)")
    ap.add_argument("--tiny", action="store_true", help="every run at dx 1/16, 3 steps (a smoke test)")
    ap.add_argument("--table", nargs="+", default=None, metavar="JSONL", help="print the tables of stored runs")
    a = ap.parse_args()
    if a.table:
        return tables(a.table)
    import warp_sph

    t0 = time.perf_counter()
    out = open(a.json, "a") if a.json else None  # appended: a later call with --start adds its runs
    for case, scheme, dx, extra in PLANS[a.plan][a.start: a.first]:
        if time.perf_counter() - t0 > a.budget_s:
            print(json.dumps({"case": case, "scheme": scheme, "dx": dx, "skipped": "budget"}), flush=True)
            continue
        kw = dict(extra, dx=dx, device=a.device, scheme=scheme)
        if a.tiny:
            kw.update(dx=0.0625, max_steps=3, **({"w": 0.375} if case.endswith("_3d") else {}))
        try:
            r = warp_sph.simulate(case, **kw)
            rec = {"case": case, "scheme": scheme, "dx": kw["dx"], "params": {k: kw[k] for k in extra}, "particles": r.particles,
                   "walls": r.summary.get("wall_particles"), "steps": r.steps, "t": r.time, "status": r.status,
                   "run_time_s": round(r.run_time_s, 2), "wall_time_s": round(r.wall_time_s, 2),
                   "operators": r.operators, "errors": r.errors, "measures": r.measures,
                   "failure": None if r.failure is None else str(r.failure)}
        except Exception as e:  # a refusal or a crash of one run does not lose the others
            rec = {"case": case, "scheme": scheme, "dx": kw["dx"], "error": f"{type(e).__name__}: {e}"}
        line = json.dumps(rec, default=float)
        print(line, flush=True)
        if out:
            out.write(line + "\n")
            out.flush()


if __name__ == "__main__":
    main()
