"""Fingerprints of a matrix of small runs and operator evaluations: a SHA-1 of every field (its bytes) and every
named error, so that a refactoring can show its numbers are unchanged (bit-identical) or say exactly which differ.

    python bench/fingerprint.py > before.json      # on the old commit
    python bench/fingerprint.py --compare before.json   # on the new one: lists every entry that differs

CPU device, one thread per launch unless WARP_SPH_THREADS says otherwise (results do not depend on it).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys

import numpy as np

import warp_sph
from warp_sph import laplacian, laplacian_names
from warp_sph.particles import SETS, make_set

RUNS = [
    ("taylor_green", {}, dict(dx=1 / 16, t_end=0.05)),
    ("taylor_green", {"divergence": "renormalised", "pressure_gradient": "renormalised_conservative"},
     dict(dx=1 / 16, t_end=0.05)),
    ("taylor_green", {"divergence": "lacome_strong", "pressure_gradient": "lacome"},
     dict(dx=1 / 16, t_end=0.05, graded=1.5)),
    ("taylor_green", {}, dict(dx=1 / 16, t_end=0.05, graded=1.5)),
    ("taylor_green", {}, dict(dx=1 / 16, t_end=0.05, integrator="predictor_corrector", jitter=0.1, alpha=0.05)),
    ("taylor_green", {}, dict(dx=1 / 16, t_end=0.05, integrator="rk4", diffusion="molteni")),
    ("taylor_green", {}, dict(dx=1 / 16, t_end=0.05, density="summation")),
    ("taylor_green", {}, dict(dx=1 / 16, t_end=0.05, dtype="float32")),
    ("hydrostatic", {}, dict(dx=0.1, t_end=0.2)),
    ("hydrostatic", {"divergence": "renormalised", "pressure_gradient": "renormalised_conservative"},
     dict(dx=0.1, t_end=0.1)),
    ("poiseuille", {}, dict(dx=0.05, t_end=0.02)),
    ("couette", {}, dict(dx=0.05, t_end=0.02)),
    ("dam_break", {}, dict(dx=0.1, t_end=0.2)),
    ("dam_break", {}, dict(dx=0.1, t_end=0.2, neighbour_skin=0.15)),  # the neighbour list (wall rows restricted)
    ("dam_break", {"divergence": "renormalised", "pressure_gradient": "renormalised_conservative"},
     dict(dx=0.1, t_end=0.1)),
    ("lake_at_rest", {}, dict(dx=0.25, t_end=1.0, jitter=0.3, h_variation=0.3)),
    ("lake_at_rest", {"flux": "lacome"}, dict(dx=0.25, t_end=1.0, jitter=0.3, h_variation=0.3, order=2)),
    ("lake_at_rest", {}, dict(dx=0.25, t_end=1.0, H0=0.15, form="hydrostatic")),
    ("stoker", {}, dict(dx=0.1, t_end=0.5)),
    ("stoker", {"flux": "renormalised_conservative"}, dict(dx=0.1, t_end=0.5, order=2)),
    ("stoker", {"flux": "lacome"}, dict(dx=0.1, t_end=0.5, order=2, jitter=0.2, h_variation=0.2)),
    ("stoker", {}, dict(dx=0.1, t_end=0.5, lagrangian=True, order=2)),
    ("stoker", {}, dict(dx=0.1, t_end=0.5, flux_function="hll", form="hydrostatic")),
    ("stoker", {}, dict(dx=0.1, t_end=0.5, dtype="float32")),
    ("ritter", {}, dict(dx=0.1, t_end=0.3)),
    ("bump_shock", {}, dict(dx=0.25, t_end=5.0, order=2)),
    # added 2026-12-25 (issue 36): the parts a layout change moves that the runs above do not reach
    ("dam_break", {}, dict(dx=0.1, t_end=0.2, shifting_correction="taylor", wall_pairs_uncorrected="divergence")),
    ("dam_break", {"divergence": "lacome_consistent_strong", "pressure_gradient": "lacome_consistent"},
     dict(dx=0.1, t_end=0.05)),
    ("dam_break", {"viscosity": "morris_tensor"}, dict(dx=0.1, t_end=0.05, nu=1e-3)),
    ("taylor_green", {"divergence": "consistent_linear_strong", "pressure_gradient": "consistent_linear"},
     dict(dx=1 / 16, t_end=0.02, jitter=0.1)),
    ("taylor_green", {}, dict(dx=1 / 16, t_end=0.05, scheme="sph_ale")),
    ("hydrostatic", {}, dict(dx=0.1, t_end=0.2, scheme="sph_ale")),
    ("dam_break", {}, dict(dx=0.1, t_end=0.2, scheme="sph_ale")),
    ("taylor_green_3d", {}, dict(dx=6.283185307179586 / 10, max_steps=6)),
    ("taylor_green_3d", {}, dict(dx=6.283185307179586 / 10, max_steps=4, scheme="sph_ale")),
    ("hydrostatic_3d", {}, dict(dx=0.1, w=0.6, t_end=0.05)),
    ("dam_break_3d", {}, dict(dx=0.125, w=0.75, tank=3.0, t_end=0.1)),
    ("dam_break_obstacle_3d", {}, dict(dx=1 / 16, t_end=0.005)),
    ("lake_at_rest", {"flux": "consistent_linear"}, dict(dx=0.25, t_end=0.5, jitter=0.3, order=2)),
]


def _digest(a) -> str:
    a = np.ascontiguousarray(np.asarray(a))
    return hashlib.sha1(a.tobytes() + str(a.dtype).encode() + str(a.shape).encode()).hexdigest()[:16]


def fingerprints(runs: bool = True) -> dict:
    out = {}
    for case, ops, kw in (RUNS if runs else []):
        key = f"run {case} {json.dumps(ops, sort_keys=True)} {json.dumps(kw, sort_keys=True)}"
        kw = dict(kw)
        r = warp_sph.simulate(case, kw.pop("scheme", None), operators=ops or None, **kw)
        entry = {"status": r.status, "steps": r.steps, "time": repr(r.time),
                 "errors": {k: repr(float(v)) for k, v in sorted({**r.errors, **r.measures}.items())},
                 "fields": {k: _digest(v) for k, v in sorted(r.fields.items())},
                 "diagnostics": {k: _digest(v) for k, v in sorted(r.diagnostics.items())}}
        out[key] = entry
        sys.stderr.write(f"{key}: {r.status} {r.steps} steps\n")
    rng = np.random.default_rng(3)
    for dim in (1, 2, 3):
        n = {1: 40, 2: 14, 3: 8}[dim]
        for kind in SETS:
            p = make_set(kind, n, dim, seed=1)
            f = rng.standard_normal(p.n)
            ev = warp_sph.Evaluator(p)
            for op in warp_sph.operator_names():
                out[f"gradient {op} {kind} {dim}"] = _digest(ev.gradient(f, op))
            if kind in ("jittered", "graded"):
                for lap in laplacian_names():
                    out[f"laplacian {lap} {kind} {dim}"] = _digest(laplacian(p, f, lap))
    # the adjoint passes (vjp of every operator on one jittered 2-D set)
    p = make_set("jittered", 10, 2, seed=2)
    f = rng.standard_normal(p.n)
    ev = warp_sph.Evaluator(p, differentiable=True)
    cot = rng.standard_normal((p.n, 2))
    for op in warp_sph.operator_names():
        try:
            a = ev.vjp(f, cot, op)
        except warp_sph.InputError as exc:  # an operator without a backward pass (refused, by name)
            out[f"vjp {op}"] = str(exc).split(":")[0]
            continue
        out[f"vjp {op}"] = {k: _digest(getattr(a, k)) for k in ("value", "values", "positions", "h", "volumes")}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--compare", metavar="JSON", help="compare with an earlier fingerprint file")
    ap.add_argument("--operators-only", action="store_true", help="only the operator evaluations (no runs)")
    args = ap.parse_args(argv)
    now = fingerprints(not args.operators_only)
    if not args.compare:
        print(json.dumps(now, indent=1, sort_keys=True))
        return 0
    with open(args.compare) as fh:
        old = json.load(fh)
    diff = 0
    if args.operators_only:
        old = {k: v for k, v in old.items() if not k.startswith("run ")}
    for k in sorted(set(old) | set(now)):
        if old.get(k) != now.get(k):
            diff += 1
            a, b = old.get(k), now.get(k)
            if isinstance(a, dict) and isinstance(b, dict):
                parts = [f"{s}.{n}" for s in ("status", "steps", "time", "errors", "fields", "diagnostics")
                         for n in (sorted(set(a.get(s, {})) | set(b.get(s, {}))) if isinstance(a.get(s), dict)
                                   else [""]) if (a.get(s, {}).get(n) if isinstance(a.get(s), dict) else a.get(s))
                         != (b.get(s, {}).get(n) if isinstance(b.get(s), dict) else b.get(s))]
                print(f"DIFFERS {k}: {', '.join(parts)}")
            else:
                print(f"DIFFERS {k}")
    print(f"{len(now)} entries, {diff} differ")
    return 1 if diff else 0


if __name__ == "__main__":
    sys.exit(main())
