"""Issue 18's extruded 3-D cases under refinement, both schemes, with the 2-D cases they extrude beside them.

Runs, in order, each (case, scheme, dx) of the plan below and prints one JSON line per run (the case's errors and
measures, steps, run time, particles); a run is skipped once the elapsed time passes --budget-s, so a device call's
deadline loses only the runs not started. Plan gpu runs every case at its defaults (the 2-D and the 3-D dam break
both shift); plan cpu reproduces the unshifted CPU runs of 2026-12-24 (docs/cases-3d.md).

    python bench/cases3d_runs.py --device cuda --budget-s 300 [--json out.jsonl] [--plan gpu|cpu] [--start N] [--first N] [--tiny]
"""

import argparse
import json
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
           [(c, s, d, {}) for d in (0.05, 0.025) for s in ("wcsph", "sph_ale") for c in ("hydrostatic_3d", "hydrostatic")] +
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


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--budget-s", type=float, default=300.0)
    ap.add_argument("--json", default=None)
    ap.add_argument("--plan", choices=sorted(PLANS), default="gpu")
    ap.add_argument("--first", type=int, default=None, help="run the first N of the plan only")
    ap.add_argument("--start", type=int, default=0, help="skip the first N of the plan (done by an earlier call)")
    ap.add_argument("--tiny", action="store_true", help="every run at dx 1/16, 3 steps (a smoke test)")
    a = ap.parse_args()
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
            rec = {"case": case, "scheme": scheme, "dx": kw["dx"], "particles": r.particles,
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
