import json, os, sys, warp_sph
out = open(os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))), "results",
                        "2026-12-24-cpu-s5", "cpu_runs.jsonl"), "a")  # (bench/results/ keeps the data)
def run(case, scheme, **kw):
    r = warp_sph.simulate(case, scheme=scheme, device="cpu", **kw)
    rec = {"case": case, "scheme": scheme, "params": dict(kw), "particles": r.particles,
           "steps": r.steps, "t": r.time, "status": r.status, "run_time_s": round(r.run_time_s, 1),
           "operators": r.operators, "errors": r.errors, "measures": r.measures}
    line = json.dumps(rec, default=float); print(line, flush=True); out.write(line + "\n"); out.flush()
jobs = sys.argv[1]
if "C" in jobs:
    for flux in ("conservative", "renormalised_conservative"):
        run("hydrostatic", "sph_ale", dx=0.05, operators={"flux": flux})
    run("hydrostatic", "sph_ale", dx=0.025, operators={"flux": "renormalised_conservative"})
if "B" in jobs:
    for dx in (0.025, 0.0125):
        run("hydrostatic", "wcsph", dx=dx, t_end=12.0)
if "A" in jobs:
    run("dam_break_3d", "sph_ale", dx=0.04, w=0.24)
if "D" in jobs:
    run("dam_break", "wcsph", dx=0.03)
    run("dam_break_3d", "wcsph", dx=0.03, w=0.24, alpha=0.125)
