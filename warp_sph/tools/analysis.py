"""What a study's table says: observed convergence orders, cost at equal accuracy, the Pareto front."""

from __future__ import annotations

import math

import numpy as np

from ..run.specs import get_case


def case_error(rows, error):
    """The error column of one case's rows: the one asked for, else the case's declared primary error."""
    if error:
        return error if error.startswith("error_") else f"error_{error}"
    if not rows:
        return None
    primary = get_case(rows[0]["case"]).primary_error
    return f"error_{primary}" if primary else None


def row_groups(rows, keys):
    out = {}
    for r in rows:
        out.setdefault(tuple(r.get(k, "") for k in keys), []).append(r)
    return out


#: What one convergence curve shares: rows of other cards (device_name) are never on one curve
CURVE = ("operators", "kernel", "dtype", "dim", "device_name")


def by_case(rows, error):
    for (case,), grp in row_groups(rows, ("case",)).items():
        col = case_error(grp, error)
        if col is None:
            continue
        ok = [r for r in grp if r["status"] == "ok" and isinstance(r.get(col), float) and np.isfinite(r[col])]
        if ok:
            yield case, col, ok


def convergence_orders(rows, error: str | None = None) -> list[dict]:
    """Observed order p of error ~ dx^p per (case, operators, kernel, dtype, dim, card), least squares in
    log-log."""
    out = []
    for case, col, ok in by_case(rows, error):
        for key, grp in row_groups(ok, CURVE).items():
            pts = sorted({(float(r["dx"]), float(r[col])) for r in grp if r[col] > 0})
            if len(pts) < 2:
                continue
            dx, e = np.array(pts).T
            order = float(np.polyfit(np.log(dx), np.log(e), 1)[0])
            out.append(dict(case=case, **dict(zip(CURVE, key)), pairing=grp[0].get("pairing", ""), error=col,
                            order=order, resolutions=len(pts)))
    return out


def _timed(rows) -> list:
    """The rows with a cost of their own (a finite wall time; the executor "together" gives none)."""
    return [r for r in rows if isinstance(r.get("wall_time_s"), float) and math.isfinite(r["wall_time_s"])]


def _curve(grp, col):
    """A convergence curve, coarse to fine: (dx, error, wall time, particles) per resolution."""
    pts = {}
    for r in grp:
        pts.setdefault(float(r["dx"]), (float(r["dx"]), float(r[col]), float(r["wall_time_s"]),
                                        float(r["particles"])))
    return sorted(pts.values(), key=lambda p: -p[0])


def default_target_error(curves) -> float:
    """The finest accuracy every curve reaches: the largest of the curves' smallest errors. Every operator
    (set) then gets a number (interpolated between two of its runs, or bounded by its coarsest run), and it is
    the most demanding level at which all can be compared — a lower target leaves some 'not reached'."""
    best = [min(p[1] for p in c) for c in curves if c]
    return float(max(best)) if best else float("nan")


def cost_to_reach(curve, eps: float) -> dict:
    """Wall time and particle count at which a curve (coarse to fine) first reaches error <= eps, interpolated
    in log-log between the two runs that bracket eps. Never extrapolated: where the coarsest run already reaches
    eps its cost is an upper bound ('upper_bound'); where no run does, NaN ('not_reached')."""
    nan = float("nan")
    for k, (_, e, t, n) in enumerate(curve):
        if e <= eps:
            if k == 0:
                return dict(wall_time_s=t, particles=n, status="upper_bound",
                            note="the coarsest run already reaches it: cost <= that run's")
            _, e0, t0, n0 = curve[k - 1]
            if e <= 0 or min(t, t0, n, n0) <= 0:
                return dict(wall_time_s=t, particles=n, status="upper_bound",
                            note="bracketed by a run of zero error or cost: cost <= that run's")
            a = (math.log(eps) - math.log(e0)) / (math.log(e) - math.log(e0))
            return dict(wall_time_s=math.exp(math.log(t0) + a * (math.log(t) - math.log(t0))),
                        particles=math.exp(math.log(n0) + a * (math.log(n) - math.log(n0))), status="interpolated",
                        note="")
    return dict(wall_time_s=nan, particles=nan, status="not_reached",
                note=f"finest error {curve[-1][1]:.3g} > target" if curve else "no successful run")


def cost_at_accuracy(rows, error: str | None = None, target=None) -> list[dict]:
    """Cost at equal accuracy: per case and operator (set), the wall time and particle count needed to reach the
    error `target` (a number, {case: number}, or None for :func:`default_target_error` per case), from its
    convergence curve. One entry per curve; `target_from` says whether the target was given or the default."""
    out = []
    for case, col, ok in by_case(rows, error):
        grp = row_groups(_timed(ok), CURVE)
        curves = {key: _curve(rs, col) for key, rs in grp.items()}
        eps = target.get(case) if isinstance(target, dict) else target
        given = eps is not None
        eps = float(eps) if given else default_target_error(curves.values())
        for key, curve in sorted(curves.items()):
            c = cost_to_reach(curve, eps)
            out.append(dict(case=case, **dict(zip(CURVE, key)), pairing=grp[key][0].get("pairing", ""), error=col,
                            target=eps, target_from="given" if given else "default (finest error every curve "
                            "reaches)", **c))
    return out


def pareto_front(rows, error: str | None = None) -> list[dict]:
    """Rows not dominated in (error, wall time) within their case: no other row is at least as good in both and
    strictly better in one."""
    front = []
    for case, col, grp in by_case(rows, error):
        grp = _timed(grp)
        for r in grp:
            dominated = any((o[col] <= r[col] and o["wall_time_s"] <= r["wall_time_s"]) and
                            (o[col] < r[col] or o["wall_time_s"] < r["wall_time_s"]) for o in grp)
            if not dominated:
                front.append(r)
    return front
