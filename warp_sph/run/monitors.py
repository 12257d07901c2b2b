"""Accuracy monitors: cheap checks, every diagnostics row, that a run which goes on without failing is still right.

A failure (a non-finite field, a particle out of the domain, a collapsed time step) stops a run. A run can also go
wrong without any of these: a particle through a wall that the domain bounds still hold, a shallow-water front that
outruns every wave the initial state can carry, energy that a dissipative scheme creates. Each scheme declares its
monitors (``Solver.monitors()``): a :class:`Monitor` names a column of the diagnostics row, how it is compared
(with the first row or with a bound of its own) and where its bound comes from. The run loop checks them on every
row it records (on the host, from numbers the row already holds: no extra device work); the first break of each
monitor is kept with step, time, particle and value, the run ends with status ``suspect`` and the reasons in its
result, its JSON, its run file and a study's table, and studies never rank it as accurate. ``strict`` turns the
first break into a failure (the run stops there; the state returned is that of the last good chunk)."""

from __future__ import annotations

import math
from dataclasses import dataclass

#: how a monitor compares its column: above (value > bound), drift (|value - first| / scale > bound) or growth
#: ((value - first) / scale > bound: a quantity that may only fall, the energy of a dissipative scheme)
KINDS = ("above", "drift", "growth")


@dataclass(frozen=True)
class Monitor:
    """One accuracy check on a diagnostics column.

    name: what is checked (``mass``, ``energy``, ``wall_penetration``, ...); column: the diagnostics row's key it
    reads; kind: above, drift or growth (KINDS); bound: the threshold on the compared value; scale: what a drift or
    growth is divided by (the first value's magnitude where 0); particle: the row's key holding the particle (a
    slot) that broke it, or ""; why: where the bound comes from (one line, printed with a break)."""

    name: str
    column: str
    kind: str
    bound: float
    why: str
    scale: float = 0.0
    particle: str = ""

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"monitor {self.name!r}: kind {self.kind!r} is not one of {KINDS}")

    def value(self, row: dict, first: dict) -> float:
        """The compared value of this row (NaN where the row lacks the column)."""
        v = float(row.get(self.column, math.nan))
        if self.kind == "above":
            return v
        v0 = float(first.get(self.column, math.nan))
        scale = self.scale if self.scale > 0 else abs(v0)
        d = (v - v0) if self.kind == "growth" else abs(v - v0)
        return d / scale if scale > 0 else d

    def check(self, row: dict, first: dict) -> dict | None:
        """The break of this row (monitor, column, value, bound, particle slot, why), or None. A NaN value is a
        break: the column is the scheme's own and was finite when the run began."""
        v = self.value(row, first)
        if v <= self.bound:
            return None
        slot = int(row[self.particle]) if self.particle and row.get(self.particle, -1) >= 0 else -1
        return {"monitor": self.name, "field": self.column, "value": v, "bound": self.bound, "slot": slot,
                "reason": describe(self, v)}


def describe(m: Monitor, v: float) -> str:
    """One line: what broke and by how much, and where the bound comes from."""
    what = {"above": f"{m.column} = {v:.4g}", "drift": f"{m.column} drifted by {v:.3g}",
            "growth": f"{m.column} grew by {v:.3g}"}[m.kind]
    rel = " (relative)" if m.kind != "above" else ""
    return f"{m.name}: {what}{rel} > {m.bound:.3g} ({m.why})"


def check_row(monitors, row: dict, first: dict, seen: set) -> list:
    """The breaks of this row by monitors not broken before (their names in `seen`, updated)."""
    out = []
    for m in monitors:
        if m.name in seen:
            continue
        b = m.check(row, first)
        if b is not None:
            seen.add(m.name)
            out.append(b)
    return out


def suspect_summary(breaks: list) -> str:
    """The breaks of a run in one line (a study table's cell)."""
    return "; ".join(f"{b['reason']} at t = {b['time']:.4g}" + (f", particle {b['particle']}"
                                                                   if b.get("particle", -1) >= 0 else "")
                     for b in breaks)


def record_breaks(monitors, diag: dict, breaks: list, particle_id, t: float) -> list:
    """Check the last row of `diag` (name -> list of values) against the monitors not broken yet; each new break
    gets the row's step and time and the particle (``particle_id(slot)``) and is appended to `breaks`; returns
    the new ones."""
    row = {k: v[-1] for k, v in diag.items()}
    first = {k: v[0] for k, v in diag.items()}
    new = check_row(monitors, row, first, {b["monitor"] for b in breaks})
    for b in new:
        slot = b.pop("slot")
        b.update(step=int(row.get("step", -1)), time=float(row.get("t", t)),
                 particle=particle_id(slot) if slot >= 0 else -1)
        breaks.append(b)
    return new
