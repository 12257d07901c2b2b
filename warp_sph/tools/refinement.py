"""Refinement tables of gradient operators on irregular sets (``warp-sph refine``; docs/sphinx-refinement.md).

Every operator on the same sets: periodic boxes of n^d particles jittered by 30 % of dx (seeded), smoothing
lengths 1.3 dx times a field that is constant, smooth (1 + 0.3 prod_a sin(2 pi x_a)) or white noise (1 + 0.3 U(-1,
1) per particle); volumes dx^d in 2-D and 3-D, in 1-D half the gaps on either side (volumes that integrate: a
conservative operator exact for linear fields needs them, docs/sphinx.md §2). Per set and operator: the pointwise
error of the gradient of the smooth field prod_a sin(2 pi x_a + phase_a) (relative L2), the weak error
max over three bumps phi of |sum_i w_i phi_i D(f)_i - int phi grad f| / |int phi grad f| (verify's), the first
moments' residual max_i |sum_j w_j A_ij x_ji^T - I| where the operator solves for them, the seconds of the set-up
(grid, correction matrices, row-sum and moment solves) and of one evaluation after it, and observed orders
(least-squares slope over the resolutions)."""

from __future__ import annotations

import json
import os
import time

import numpy as np

from ..io.atomic import write_text_atomic
from ..ops.evaluate import Evaluator
from ..particles import Particles, jittered_lattice, smooth_field_at
from .verify import observed_order, weak_errors

PAGE, DATA = "docs/sphinx-refinement.md", "docs/sphinx-refinement.json"
OPERATORS = ("sphinx", "consistent_linear", "renormalised", "classic")
H_FIELDS = ("constant", "smooth", "noise")
#: points per axis: quick (the CI's check) and full (the page)
RESOLUTIONS = {"quick": {1: (32, 64, 128)}, "full": {1: (32, 64, 128, 256), 2: (10, 20, 40), 3: (8, 12, 16)},
               "large": {1: (32, 64, 128, 256, 512), 2: (20, 40, 80), 3: (8, 12, 16, 24)}}  # large: on a GPU
JITTER = 0.3


def gap_volumes(x: np.ndarray, length: float = 1.0) -> np.ndarray:
    """Volumes of 1-D points on a periodic line of this length: half the gaps on either side of each (volumes that
    integrate, unlike dx on jittered positions)."""
    o = np.argsort(x)
    gaps = np.diff(np.concatenate([x[o], [x[o[0]] + length]]))
    w = np.empty(len(x))
    w[o] = 0.5 * (gaps + np.roll(gaps, 1))
    return w


def refinement_set(n: int, dim: int, h_field: str, seed: int = 1) -> Particles:
    """The periodic jittered set of the tables (see the module docstring)."""
    q = jittered_lattice(n, dim, jitter=JITTER, seed=seed)
    x = q.positions
    scale = {"constant": lambda: np.ones(q.n),
             "smooth": lambda: 1.0 + 0.3 * np.prod(np.sin(2 * np.pi * x), axis=1),
             "noise": lambda: 1.0 + 0.3 * np.random.default_rng(seed + 10 * dim).uniform(-1, 1, q.n)}[h_field]()
    w = gap_volumes(x[:, 0]) if dim == 1 else q.volumes
    return Particles(x, w, q.h * scale, box=q.box, periodic=q.periodic)


def measure(p: Particles, operator: str, device=None, dtype: str = "float64") -> dict:
    """One operator on one set: errors, moment residual, set-up and evaluation seconds."""
    f, exact = smooth_field_at(p.positions, p.box)
    t0 = time.perf_counter()
    ev = Evaluator(p, dtype=dtype, device=device)
    D = ev.gradient(f, operator)
    setup = time.perf_counter() - t0
    t1 = time.perf_counter()
    ev.gradient(f, operator)
    once = time.perf_counter() - t1
    rep = ev.info(operator).row_sum
    weak, _ = weak_errors(p, D, f)
    return {"error": float(np.sqrt(np.sum((D - exact) ** 2) / np.sum(exact**2))), "weak": weak,
            "moments": float(rep.moment_residual) if rep is not None and rep.moment_iterations else None,
            "iterations": int(rep.moment_iterations + rep.iterations) if rep is not None else 0,
            "setup_s": setup, "eval_s": once}


def refine(mode: str = "full", operators=OPERATORS, dims=None, h_fields=H_FIELDS, device=None, progress=None) -> dict:
    """The tables as a dict (rows: one per dim, h field, operator, with per-n measurements and orders)."""
    res = RESOLUTIONS[mode]
    rows = []
    for dim in (dims or sorted(res)):
        for hf in h_fields:
            sets = [refinement_set(n, dim, hf) for n in res[dim]]
            for op in operators:
                runs = [measure(p, op, device) for p in sets]
                dx = [1.0 / n for n in res[dim]]
                rows.append({"dim": dim, "h": hf, "operator": op, "n": list(res[dim]), "runs": runs,
                             "order": observed_order(dx, [r["error"] for r in runs]),
                             "weak_order": observed_order(dx, [r["weak"] for r in runs])})
                if progress:
                    progress(f"{dim}-D {hf:8s} {op:18s} " + " ".join(f"{r['error']:.3g}" for r in runs))
    return {"mode": mode, "jitter": JITTER, "rows": rows}


def _g(x) -> str:
    return "–" if x is None or (isinstance(x, float) and not np.isfinite(x)) else f"{x:.3g}"


def page(result: dict, command: str, card: str) -> str:
    """docs/sphinx-refinement.md: one table per dimension and h field."""
    out = [f"# Refinement of the gradient operators on irregular sets ({result['mode']})", "",
           f"Generated by `{command}` (do not edit; {card}). Periodic sets jittered by {int(result['jitter'] * 100)} "
           f"% of dx, h = 1.3 dx times the h field, float64; what each column measures: "
           f"`warp_sph/tools/refinement.py`; what it means: docs/sphinx.md.", ""]
    keys = sorted({(r["dim"], r["h"]) for r in result["rows"]}, key=lambda k: (k[0], H_FIELDS.index(k[1])))
    for dim, hf in keys:
        rows = [r for r in result["rows"] if r["dim"] == dim and r["h"] == hf]
        ns = " / ".join(str(n) for n in rows[0]["n"])
        out += [f"## {dim}-D, h field {hf} (n = {ns} per axis)", "",
                "| operator | error per n | order | weak error per n | weak order | moment residual (finest) | "
                "CG iterations (finest) | set-up / evaluation [s] (finest) |", "|---|---|---|---|---|---|---|---|"]
        for r in rows:
            last = r["runs"][-1]
            out.append(f"| `{r['operator']}` | {' / '.join(_g(x['error']) for x in r['runs'])} | {_g(r['order'])} | "
                       f"{' / '.join(_g(x['weak']) for x in r['runs'])} | {_g(r['weak_order'])} | "
                       f"{_g(last['moments'])} | {last['iterations']} | {last['setup_s']:.2f} / {last['eval_s']:.4f} |")
        out.append("")
    return "\n".join(out)


def write(result: dict, root: str, command: str, card: str) -> list:
    """Write the page and its JSON under root; returns the paths."""
    paths = [os.path.join(root, PAGE), os.path.join(root, DATA)]
    os.makedirs(os.path.dirname(paths[0]), exist_ok=True)
    write_text_atomic(paths[0], page(result, command, card))
    write_text_atomic(paths[1], json.dumps(result, indent=1) + "\n")
    return paths
