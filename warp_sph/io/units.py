"""Units of the stored fields: every dataset of a run file carries its physical dimension, and its SI unit where
the case is stated in SI.

A scheme's solver names the dimension of each field and diagnostic (:meth:`warp_sph.run.solver.Solver.dimensions`)
in base dimensions L (length), M (mass), T (time), written as H5MD unit strings are: factors separated by a space,
each followed by a signed power where it is not 1 (``"M L-1 T-2"`` is a pressure, ``"1"`` a pure number). A case
states its unit system (:attr:`warp_sph.run.specs.CaseSpec.units`): ``"SI"`` (metres, kilograms, seconds: the
dam break with g = 9.81 and rho0 = 1000), or the reference scales a nondimensional case is written in (the
Taylor-Green vortex: lengths in the period, velocities in the peak speed). Each dataset gets the attributes

    dimension   always, e.g. "L T-1"
    unit        the SI unit in H5MD syntax ("m s-1", "kg m-1 s-2"), only when the case is in SI

and the file's root ``unit_system`` ("SI", "nondimensional" or "unstated") and ``reference_scales`` (the case's
own words). A 2-D run is per unit depth: its mass is "M L-1" (kg per metre of depth), its density "M L-3"."""

from __future__ import annotations

import re

#: base dimension -> SI unit symbol
SI = {"L": "m", "M": "kg", "T": "s"}

_FACTOR = re.compile(r"^([LMT])([+-]?\d+)?$")


def _factors(dimension: str) -> dict:
    """'M L-1 T-2' -> {'M': 1, 'L': -1, 'T': -2}; '1' -> {} (refuses anything else: the tables are code)."""
    out: dict = {}
    for tok in dimension.split():
        if tok == "1":
            continue
        m = _FACTOR.match(tok)
        if not m or m.group(1) in out:
            raise ValueError(f"dimension {dimension!r}: {tok!r} is not L, M or T with an optional signed power, "
                             f"each once")
        out[m.group(1)] = int(m.group(2) or 1)
    return out


def dimension_string(factors: dict) -> str:
    """{'M': 1, 'L': -1} -> 'M L-1' (canonical order M L T; '1' for a pure number)."""
    parts = [b + ("" if p == 1 else f"{p:+d}" if p > 0 else str(p)) for b in "MLT" if (p := factors.get(b, 0))]
    return " ".join(parts) or "1"


def si_unit(dimension: str) -> str:
    """The SI unit of a dimension in H5MD's unit-string syntax: 'M L-1 T-2' -> 'kg m-1 s-2', '1' -> '1'."""
    f = _factors(dimension)
    parts = [SI[b] + ("" if p == 1 else f"{p:+d}" if p > 0 else str(p)) for b in "MLT" if (p := f.get(b, 0))]
    return " ".join(parts) or "1"


def times(*dimensions: str) -> str:
    """The product of dimensions ('M L-3', 'L3' -> 'M')."""
    total: dict = {}
    for d in dimensions:
        for b, p in _factors(d).items():
            total[b] = total.get(b, 0) + p
    return dimension_string(total)


def lookup(table: dict, name: str) -> str | None:
    """The dimension of `name` in a solver's table: the name itself, else the longest 'prefix*' entry that
    matches (probes: 'pressure_*'), else None."""
    if name in table:
        return table[name]
    best = max((k for k in table if k.endswith("*") and name.startswith(k[:-1])), key=len, default=None)
    return table[best] if best else None


def system_of(units: str | None) -> str:
    """A case's declaration -> the root attribute unit_system."""
    if not units:
        return "unstated"
    return "SI" if units == "SI" else "nondimensional"


def record(case_units: str | None, table: dict) -> dict:
    """What a run writer stores: the system, the case's words and the solver's dimension table."""
    return {"system": system_of(case_units), "scales": case_units or "", "dimensions": dict(table)}


def attrs_for(units: dict | None, name: str) -> dict:
    """The attributes of dataset `name` under a run's units record (empty where the name has no declared
    dimension)."""
    if not units:
        return {}
    d = lookup(units.get("dimensions", {}), name)
    if d is None:
        return {}
    d = dimension_string(_factors(d))  # canonical: "L+2 T-1"
    out = {"dimension": d}
    if units.get("system") == "SI":
        out["unit"] = si_unit(d)
    return out


def unit_label(units: dict | None, name: str) -> str:
    """A label for a figure's axis: '[kg m-1 s-2]' in SI, '[M L-1 T-2]' in a case's reference scales, '' where
    the field has no declared dimension."""
    a = attrs_for(units, name)
    if not a:
        return ""
    return f"[{a.get('unit', a['dimension'])}]"
