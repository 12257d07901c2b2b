"""Particle-shifting ablations of the wcsph scheme (docs/validation.md §2, "Particle shifting"): shifting off / on /
on + the Taylor (ALE) correction of the shifted fields (shifting_correction = taylor), against c0, dx, the pairing
and the CFL number, on Taylor-Green, the dam break and the hydrostatic tank.

    python bench/validation/wcsph_shifting.py --out shifting.jsonl [--groups tgv cfl dam_break hydrostatic] [--dx 0.04 0.02]
    python bench/validation/wcsph_shifting.py --out shifting.jsonl --tables      # the markdown tables of what is in the file

Each run is one JSON line (case, settings, errors, measures, momentum drift, steps, wall time); runs already in
the file are skipped, so an interrupted sweep resumes. Sequential, one process (kernels compiled once).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time

import numpy as np

PAIRS = {"default": None, "classic": {"divergence": "classic", "pressure_gradient": "conservative"}}
SHIFT = {"off": {"shifting": False}, "on": {"shifting": True, "shifting_correction": "none"},
         "taylor": {"shifting": True, "shifting_correction": "taylor"}}
T8 = 8.0 / math.sqrt(2 * 9.81)  # the dam break to T = t sqrt(2 g / a) = 8


def configs(groups, dxs):
    if "tgv" in groups:  # shifting on / on + taylor first, off (the scheme fails without shifting) last
        for dx in dxs:
            for shifts in (("on", "taylor"), ("off",)):
                for pair in PAIRS:
                    for c0 in (10.0, 20.0, 40.0):
                        for sh in shifts:
                            yield dict(case="taylor_green", pair=pair, dx=dx, c0=c0, shift=sh, cfl=0.25)
    if "cfl" in groups:
        for pair in PAIRS:
            for sh in ("on", "taylor"):
                for cfl in (0.125,):
                    yield dict(case="taylor_green", pair=pair, dx=0.02, c0=10.0, shift=sh, cfl=cfl)
    if "dam_break" in groups:
        for sh in SHIFT:
            yield dict(case="dam_break", pair="default", dx=0.05, shift=sh, t_end=T8)
    if "hydrostatic" in groups:
        for sh in SHIFT:
            yield dict(case="hydrostatic", pair="default", dx=0.05, shift=sh)


def key(c):
    return json.dumps(c, sort_keys=True)


def run(c):
    import warp_sph

    params = dict(dx=c["dx"], **SHIFT[c["shift"]])
    for k in ("c0", "cfl", "t_end"):
        if k in c:
            params[k] = c[k]
    t0 = time.time()
    r = warp_sph.simulate(c["case"], operators=PAIRS[c["pair"]], **params)
    d = r.diagnostics
    mass = float(d["mass"][0])
    drift = max(float(np.max(np.abs(d[k] - d[k][0]))) for k in ("momentum_x", "momentum_y"))
    return {"config": c, "status": r.status, "errors": r.errors, "measures": r.measures, "steps": r.steps,
            "wall_s": time.time() - t0, "momentum_drift": drift / mass,  # max |P(t) - P(0)| / (M U), U = 1
            "mass_ptp": float(np.ptp(d["mass"])) / mass, "t": float(d["t"][-1])}


def tables(path):
    rows = [json.loads(line) for line in open(path)]
    by = {key(r["config"]): r for r in rows}
    out = []
    tg = [r for r in rows if r["config"]["case"] == "taylor_green" and r["config"]["cfl"] == 0.25]
    for pair in PAIRS:
        out.append(f"\nTaylor-Green, pairing {pair}: velocity_l1_vector / kinetic_energy_error / ke_decay_rate_error "
                   f"(momentum drift)\n")
        out.append("| dx | c0 | shifting off | on | on + taylor |\n|---|---|---|---|---|")
        for dx in sorted({r["config"]["dx"] for r in tg}, reverse=True):
            for c0 in (10.0, 20.0, 40.0):
                cells = []
                for sh in SHIFT:
                    r = by.get(key(dict(case="taylor_green", pair=pair, dx=dx, c0=c0, shift=sh, cfl=0.25)))
                    if r is None:
                        cells.append("not run")
                    elif r["status"] != "ok":
                        cells.append(f"fails ({r['status'][:40]})")
                    else:
                        e = r["errors"]
                        cells.append(f"{e['velocity_l1_vector']:.4f} / {100 * e['kinetic_energy_error']:.2f} % / "
                                     f"{100 * e['ke_decay_rate_error']:.2f} % ({r['momentum_drift']:.1e})")
                out.append(f"| {dx:g} | {c0:g} | " + " | ".join(cells) + " |")
    out.append("\nCFL (Taylor-Green dx 0.02, c0 = 10): velocity_l1_vector / kinetic_energy_error / steps\n")
    out.append("| pairing | shifting | cfl 0.25 | cfl 0.125 |\n|---|---|---|---|")
    for pair in PAIRS:
        for sh in ("on", "taylor"):
            cells = []
            for cfl in (0.25, 0.125):
                r = by.get(key(dict(case="taylor_green", pair=pair, dx=0.02, c0=10.0, shift=sh, cfl=cfl)))
                cells.append("not run" if r is None else
                             f"{r['errors']['velocity_l1_vector']:.4f} / "
                             f"{100 * r['errors']['kinetic_energy_error']:.2f} % / {r['steps']}")
            out.append(f"| {pair} | {sh} | " + " | ".join(cells) + " |")
    for case in ("dam_break", "hydrostatic"):
        rs = [r for r in rows if r["config"]["case"] == case]
        if not rs:
            continue
        out.append(f"\n{case}\n")
        for r in rs:
            m = {**r["errors"], **r["measures"]}
            vals = ", ".join(f"{k} {v:.4g}" for k, v in m.items() if isinstance(v, float))
            out.append(f"- shifting {r['config']['shift']}: {r['status']}, {vals}, steps {r['steps']}, "
                       f"wall {r['wall_s']:.0f} s")
    return "\n".join(out)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True)
    ap.add_argument("--groups", nargs="+", default=["tgv", "cfl", "dam_break", "hydrostatic"])
    ap.add_argument("--dx", nargs="+", type=float, default=[0.04, 0.02])
    ap.add_argument("--tables", action="store_true")
    a = ap.parse_args()
    if a.tables:
        print(tables(a.out))
        return
    done = set()
    if os.path.exists(a.out):
        done = {key(json.loads(line)["config"]) for line in open(a.out)}
    for c in configs(a.groups, a.dx):
        if key(c) in done:
            continue
        res = run(c)
        with open(a.out, "a") as f:
            f.write(json.dumps(res) + "\n")
        print(key(c), res["status"], f"{res['wall_s']:.0f} s", flush=True)


if __name__ == "__main__":
    main()
