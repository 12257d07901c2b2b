"""The validation matrix (issue #38 item 2): every case that declares a :class:`~warp_sph.plugin.Validation`, run
with its scheme's defaults at its resolutions, its primary error against the tolerance it declares.

A row passes (✔) when every resolution's run is ``ok`` (not ``suspect``, not failed), the primary error at the
finest resolution is within the tolerance and it fell under refinement (finest below coarsest; not asked of an
``exact`` case, whose error is round-off). Otherwise (✘) the row says which of these broke. ``quick``: the 2-D and
1-D cases at their quick resolutions (minutes on a CPU: the CI runs it); ``full``: every case at its full
resolutions, the 3-D ones included (a GPU)."""

from __future__ import annotations

import json
import math
import os
import time

import numpy as np

from ..base.errors import InputError
from ..io.atomic import atomic_path, jsonable, write_text_atomic
from ..run.simulate import simulate
from ..run.specs import case_names, get_case, get_scheme

#: the page and its data (written by ``warp-sph validate --write``, relative to the repository)
PAGE, DATA, FIGURE = "docs/validation-matrix.md", "docs/validation-matrix.json", "docs/validation-matrix.png"


def matrix_cases(mode: str = "quick", cases=None) -> list:
    """The cases of a matrix: those with a validation and resolutions for the mode (in name order)."""
    names = list(cases) if cases else case_names()
    out = []
    for n in names:
        v = get_case(n).validation
        if v is None:
            if cases:
                raise InputError(f"case {n!r} declares no validation (CaseSpec.validation): it is not in the matrix")
            continue
        if (v.quick if mode == "quick" else (v.full or v.quick)):
            out.append(n)
    return out


def validate(mode: str = "quick", cases=None, device: str | None = None, progress=None) -> dict:
    """Run the matrix; returns {"mode", "device", "rows": [...]}, one row per case (see :func:`row_verdict`)."""
    if mode not in ("quick", "full"):
        raise InputError(f"mode must be 'quick' or 'full', got {mode!r}")
    rows = []
    for name in matrix_cases(mode, cases):
        case = get_case(name)
        v = case.validation
        dxs = v.quick if mode == "quick" else (v.full or v.quick)
        runs = []
        for dx in dxs:
            t0 = time.perf_counter()
            params = {"dx": float(dx)}
            if device:
                params["device"] = device
            res = simulate(name, **params)
            runs.append({"dx": float(dx), "status": res.status, "particles": res.particles,
                         "wall_time_s": time.perf_counter() - t0, "errors": dict(res.errors),
                         "suspect": [b["reason"] for b in res.suspect],
                         "failure": (res.failure or {}).get("reason", "")})
            if progress:
                progress(f"{name} dx = {dx:g}: {res.status} {case.primary_error} = "
                         f"{res.errors.get(case.primary_error, float('nan')):.4g}")
        rows.append(row_verdict(name, runs))
    return {"mode": mode, "device": device or "default", "rows": rows}


def row_verdict(name: str, runs: list) -> dict:
    """A matrix row: the case, its scheme and defaults, the primary error per resolution, the observed order (least
    squares in log-log), whether it passes and why not."""
    case = get_case(name)
    v, prim = case.validation, case.primary_error
    errs = [float(r["errors"].get(prim, math.nan)) for r in runs]
    dxs = [r["dx"] for r in runs]
    why = []
    bad = [r for r in runs if r["status"] != "ok"]
    for r in bad:
        why.append(f"dx = {r['dx']:g} {r['status']}" + (f" ({r['suspect'][0].split(':')[0]})" if r["suspect"] else
                                                          f" ({r['failure']})" if r["failure"] else ""))
    finest = errs[-1]
    if not math.isfinite(finest):
        why.append(f"no {prim} at the finest dx")
    elif finest > v.tolerance:
        why.append(f"{prim} {finest:.3g} > {v.tolerance:g}")
    if not v.exact and all(math.isfinite(e) for e in (errs[0], finest)) and not finest < errs[0]:
        why.append("does not fall under refinement")
    pts = [(d, e) for d, e in zip(dxs, errs) if math.isfinite(e) and e > 0]
    order = float(np.polyfit(np.log([p[0] for p in pts]), np.log([p[1] for p in pts]), 1)[0]) \
        if len(pts) >= 2 and not v.exact else math.nan
    scheme = get_scheme(case.scheme)
    defaults = ", ".join(f"{k}={x[0]}" for k, x in scheme.slots.items()) if scheme.slots else ""
    return {"case": name, "scheme": case.scheme, "operators": defaults, "error": prim, "tolerance": v.tolerance,
            "source": v.source, "sensitivity": v.sensitivity, "sensitivity_source": v.sensitivity_source,
            "exact": v.exact, "dx": dxs, "errors": errs, "order": order,
            "wall_time_s": sum(r["wall_time_s"] for r in runs), "passed": not why, "why": "; ".join(why),
            "runs": runs}


def _fmt(x) -> str:
    return "–" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.3g}"


def page(result: dict, command: str, card: str) -> str:
    """The matrix as markdown: one table (✔/✘ with the numbers), then each row's tolerance source."""
    rows = result["rows"]
    n_ok = sum(r["passed"] for r in rows)
    out = [f"# Validation matrix ({result['mode']})", "",
           f"Generated by `{command}` (do not edit; {card}). Every case that declares a validation runs with its "
           f"scheme's defaults at its {result['mode']} resolutions; ✔ needs every run `ok` (not `suspect`, not "
           f"failed), the primary error at the finest dx within the case's tolerance, and that error below the "
           f"coarsest one (docs/validation.md keeps the prose; `warp_sph/tools/validate.py` the rules). "
           f"**{n_ok} of {len(rows)} rows pass.**", "",
           f"![error against dx and against run time per case]({FIGURE.split('/')[-1]})", "",
           "| | case | scheme (defaults) | primary error | dx | error per dx | order | tolerance | run time [s] | "
           "why not |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        dx = " / ".join(f"{d:g}" for d in r["dx"])
        errs = " / ".join(_fmt(e) for e in r["errors"])
        out.append(f"| {'✔' if r['passed'] else '✘'} | {r['case']} | {r['scheme']} ({r['operators']}) | "
                   f"{r['error']} | {dx} | {errs} | {_fmt(r['order'])} | {r['tolerance']:g} | "
                   f"{r['wall_time_s']:.1f} | {r['why']} |")
    out += ["", "## Where each tolerance comes from", ""]
    out += [f"- **{r['case']}** ({r['error']} ≤ {r['tolerance']:g}): {r['source']}"
            + (f". Round-off sensitivity ±{r['sensitivity']:.0%}: {r['sensitivity_source']}"
               if r.get("sensitivity") else "") for r in rows]
    return "\n".join(out) + "\n"


def figure(result: dict, path: str) -> None:
    """Per case: the primary error against dx (left) and against run time (right); ✘ rows in red."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullFormatter

    rows = [r for r in result["rows"] if any(math.isfinite(e) and e > 0 for e in r["errors"])]
    n = len(rows)
    fig, axes = plt.subplots(n, 2, figsize=(7.5, 1.9 * n), squeeze=False)
    for (ax1, ax2), r in zip(axes, rows):
        col = "tab:green" if r["passed"] else "tab:red"
        e = [x if math.isfinite(x) and x > 0 else np.nan for x in r["errors"]]
        ax1.loglog(r["dx"], e, "o-", color=col)
        ax1.axhline(r["tolerance"], ls=":", color="0.4")
        ax1.set_title(f"{r['case']}: {r['error']}", fontsize=8)
        ax1.set_xlabel("dx", fontsize=7)
        ax2.loglog([x["wall_time_s"] for x in r["runs"]], e, "s-", color=col)
        ax2.axhline(r["tolerance"], ls=":", color="0.4")
        ax2.set_xlabel("run time [s]", fontsize=7)
        for ax in (ax1, ax2):
            ax.tick_params(labelsize=6)
            ax.xaxis.set_minor_formatter(NullFormatter())  # (decade labels only: the minor ones overlap)
            ax.yaxis.set_minor_formatter(NullFormatter())
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)


def write(result: dict, root: str, command: str, card: str) -> list:
    """Write the page, its JSON and its figure under `root` (atomically); returns the paths."""
    paths = [os.path.join(root, p) for p in (PAGE, DATA, FIGURE)]
    write_text_atomic(paths[0], page(result, command, card))
    write_text_atomic(paths[1], json.dumps(jsonable(result), indent=1))
    figure(result, paths[2])
    return paths
