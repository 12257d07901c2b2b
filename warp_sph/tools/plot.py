"""Figures of studies and stability maps (matplotlib, the `plot` extra; imported only when a figure is asked)."""

from __future__ import annotations

import math

import numpy as np

from ..base.errors import InputError
from .analysis import CURVE, by_case, cost_at_accuracy, pareto_front, row_groups


def plot_study(rows, path: str, error: str | None = None, target=None) -> str:
    """Error against resolution and against wall time, one curve per operator set, one row of panels per case;
    the target error of the cost at equal accuracy as a dotted line, each curve's cost to reach it as a star
    (filled: interpolated; open: an upper bound, the coarsest run already below it) and in the legend."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        import matplotlib.ticker
    except ImportError:
        raise InputError("plotting needs matplotlib: pip install 'warp-sph[plot]'") from None
    per_case = list(by_case(rows, error))
    if not per_case:
        raise InputError("nothing to plot: no successful row with a finite error")
    fig, axes = plt.subplots(len(per_case), 2, figsize=(11, 3.8 * len(per_case)), squeeze=False)
    for ax_row, (case, col, ok) in zip(axes, per_case):
        front = {id(r) for r in pareto_front(ok, col)}
        costs = {tuple(c[k] for k in CURVE): c for c in cost_at_accuracy(ok, col, target)}
        grp = row_groups(ok, CURVE)
        several = {k: len({key[i] for key in grp}) > 1 for i, k in enumerate(CURVE)}
        eps = next(iter(costs.values()))["target"] if costs else float("nan")
        for key, rs in sorted(grp.items()):
            rs = sorted(rs, key=lambda r: r["dx"])
            label = rs[0].get("pairing") or (key[0].split("=", 1)[-1] if key[0].count("=") == 1 else key[0])
            extra = [str(v) for k, v in zip(CURVE[1:], key[1:]) if several[k]]
            if extra:
                label += f" ({', '.join(extra)})"
            c = costs.get(key)
            if c and c["status"] != "not_reached":
                label += f": {'<= ' if c['status'] == 'upper_bound' else ''}{c['wall_time_s']:.2g} s"
            elif c:
                label += ": not reached"
            line = ax_row[0].loglog([r["dx"] for r in rs], [r[col] for r in rs], "o-", label=label)[0]
            ax_row[1].loglog([r["wall_time_s"] for r in rs], [r[col] for r in rs], "o-", color=line.get_color(),
                             label=label)
            if c and c["status"] != "not_reached":
                ax_row[1].plot([c["wall_time_s"]], [eps], "*", ms=11, color=line.get_color(),
                               mfc=line.get_color() if c["status"] == "interpolated" else "none")
        pf = sorted([r for r in ok if id(r) in front], key=lambda r: r["wall_time_s"])
        ax_row[1].loglog([r["wall_time_s"] for r in pf], [r[col] for r in pf], "k--", lw=1, label="Pareto front")
        if math.isfinite(eps) and eps > 0:
            for ax in ax_row:
                ax.axhline(eps, color="0.4", ls=":", lw=1)
            ax_row[1].plot([], [], ":", color="0.4", label=f"target error {eps:.3g} (cost at accuracy)")
        name = col.replace("error_", "")
        ax_row[0].set(xlabel="dx", ylabel=name, title=f"{case}: convergence")
        devs = sorted({r.get("device_name") or r.get("device") or "" for r in ok} - {""})
        ax_row[1].set(xlabel="wall time per run [s]" + (f" ({'; '.join(devs)})" if len(devs) == 1 else ""),
                      ylabel=name, title=f"{case}: error vs cost")
        dxs = sorted({r["dx"] for r in ok})
        ts = [r["wall_time_s"] for r in ok]
        for ax, ticks in ((ax_row[0], dxs), (ax_row[1], np.geomspace(min(ts), max(ts), 4))):
            ax.grid(True, which="both", alpha=0.3)
            ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
            ax.set_xticks(ticks)
            ax.xaxis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%.2g"))
            ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def plot_stability(result: dict, path: str) -> str:
    """The map as a figure: o stable, x failed (with the time to failure), - refused, per operator set and value."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ops = sorted(result["map"])
    labels = {r["operators"]: r.get("pairing") or r["operators"].split("=", 1)[-1] for r in result["rows"]}
    vals = result["values"]
    fig, ax = plt.subplots(figsize=(2.5 + 1.0 * len(vals), 1.0 + 0.45 * len(ops)))
    for yi, op in enumerate(ops):
        for r in result["rows"]:
            if r["operators"] != op:
                continue
            xi = vals.index(r["value"])
            if r["status"] == "refused":
                ax.scatter([xi], [yi], marker="_", s=80, color="0.5")
                continue
            ok = r["status"] == "ok"
            ax.scatter([xi], [yi], marker="o" if ok else "x", s=80, color="tab:green" if ok else "tab:red")
            t = r.get("time_to_failure")
            if not ok and isinstance(t, float) and math.isfinite(t):
                ax.annotate(f"t={t:.3g}", (xi, yi), xytext=(6, 4), textcoords="offset points", fontsize=7)
    ax.set_xticks(range(len(vals)), [f"{v:g}" if isinstance(v, float) else str(v) for v in vals])
    ax.set_yticks(range(len(ops)), [labels.get(o, o) for o in ops])
    ax.set_ylim(-0.5, len(ops) - 0.5)
    ax.set_xlabel(f"{result['sweep']}   (o stable, x failed at t, - refused)")
    ax.set_title(f"{result.get('case', '')}: stability map", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path
