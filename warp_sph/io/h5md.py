"""The trajectory of a run in the H5MD layout (de Buyl, Colberg & Höfling, CPC 185:1546, 2014; H5MD 1.1 with its
units module), read by the tools of that ecosystem (MDAnalysis, pyh5md, h5md-tools) and by :func:`read_h5md`.

How a run file maps onto it (``write_h5md``; ``--format h5md`` writes ``<run>.h5md`` beside the run file):

    /h5md                       version [1, 1]; author (name), creator (name "warp-sph", version)
      /modules/units            version [1, 0], system "SI" (only where the case is in SI)
    /particles/fluid            the snapshots (the final state alone when the run kept none)
      /box                      dimension, boundary ("periodic" / "none" per axis), edges (when the box is known)
      /position                 step [n], time [n], value [n][N][D]
      /<field>                  step, time, value [n][N] or [n][N][D]: velocity, density, pressure, depth, ...
    /particles/walls            the wall particles (time-independent: position [N][D] and their fields)
    /observables/<name>         step [m], time [m], value [m]: the diagnostics' time series
    /parameters                 (outside H5MD's modules, as the specification allows) case, scheme, operators,
                                params, run_id, unit_system, reference_scales

Every ``value`` (and ``time``) carries H5MD's ``unit`` attribute where the case is in SI, and warp-sph's
``dimension`` attribute always (warp_sph/io/units.py)."""

from __future__ import annotations

import getpass
import json
import os

import h5py
import numpy as np

from .._version import __version__
from ..base.errors import InputError
from .atomic import VIEWER_ONLY, atomic_h5, h5_attr, h5md_path, open_h5
from .units import attrs_for

#: the H5MD version written
H5MD_VERSION = (1, 1)


def _units_of(f) -> dict:
    dims = {}
    for gname in ("diagnostics", "walls", "final"):
        for k, d in (f[gname].items() if gname in f else ()):
            if isinstance(d, h5py.Dataset) and "dimension" in d.attrs:
                dims[k] = str(h5_attr(d.attrs["dimension"]))
    return {"system": str(h5_attr(f.attrs.get("unit_system", "unstated"))), "dimensions": dims}


def _set_units(d, units: dict, name: str) -> None:
    for k, v in attrs_for(units, name).items():
        d.attrs[k] = v


def _box(g, dim: int, summary: dict) -> None:
    box = g.create_group("box")
    box.attrs["dimension"] = np.int32(dim)
    periodic = list(summary.get("periodic") or [False] * dim)[:dim]
    box.attrs["boundary"] = np.array(["periodic" if p else "none" for p in periodic], dtype="S8")
    if summary.get("box"):
        lo_hi = np.asarray(summary["box"], dtype=np.float64)[:dim]
        box.create_dataset("edges", data=lo_hi[:, 1] - lo_hi[:, 0])


def _frames(f) -> list:
    """(step, time, group) of each frame: the snapshots, else the final state."""
    snaps = f.get("snapshots")
    frames = [(int(g.attrs["step"]), float(g.attrs["time"]), g) for _, g in sorted(snaps.items())] if snaps else []
    if not frames and "final" in f:
        frames = [(int(f.attrs.get("steps", 0)), float(f.attrs.get("time", 0.0)), f["final"])]
    return frames


def _trajectories(out, f, units: dict, dim: int) -> None:
    frames = _frames(f)
    if not frames:
        return
    g = out.require_group("particles").create_group("fluid")
    _box(g, dim, json.loads(f["summary"].attrs["json"]) if "summary" in f else {})
    steps = np.array([s for s, _, _ in frames], dtype=np.int64)
    times = np.array([t for _, t, _ in frames], dtype=np.float64)
    names = [k for k, d in frames[0][2].items() if isinstance(d, h5py.Dataset) and k not in VIEWER_ONLY
             and not k.endswith("_xyz")]
    for name in names:
        value = np.stack([np.asarray(fr[name][()]) for _, _, fr in frames])
        if name == "x" and value.ndim == 2:  # 1-D positions: [n][N][1]
            value = value[:, :, None]
        e = g.create_group("position" if name == "x" else name)
        e.create_dataset("step", data=steps)
        _set_units(e.create_dataset("time", data=times), units, "t")
        _set_units(e.create_dataset("value", data=value), units, name)


def _walls(out, f, units: dict, dim: int) -> None:
    if "walls" not in f or "x" not in f["walls"]:
        return
    g = out.require_group("particles").create_group("walls")
    _box(g, dim, json.loads(f["summary"].attrs["json"]) if "summary" in f else {})
    for name, d in f["walls"].items():
        if name in VIEWER_ONLY or name.endswith("_xyz"):
            continue
        _set_units(g.create_dataset("position" if name == "x" else name, data=d[()]), units, name)


def _observables(out, f, units: dict) -> None:
    diag = f.get("diagnostics")
    if diag is None or "t" not in diag or "step" not in diag:  # files of runs before rows recorded their step
        return
    obs = out.create_group("observables")
    steps, times = diag["step"][()].astype(np.int64), diag["t"][()]
    for name, d in diag.items():
        if name in ("t", "step"):
            continue
        e = obs.create_group(name)
        e.create_dataset("step", data=steps)
        _set_units(e.create_dataset("time", data=times), units, "t")
        _set_units(e.create_dataset("value", data=d[()]), units, name)


def write_h5md(run_file: str, out: str | None = None, source: str | None = None) -> str:
    """Write the trajectory of run file `run_file` in the H5MD layout (module docstring) to `out` (default:
    ``<run file without .h5>.h5md``), atomically; `source` is the file to read (the working file a run is about
    to rename to `run_file`). Returns the path written."""
    out = os.fspath(out or h5md_path(run_file))
    f = open_h5(source or run_file, "run file")
    with f, atomic_h5(out) as h:
        if "final" not in f or "x" not in f["final"]:
            raise InputError(f"{run_file} is not a finished warp-sph run file (no final fields): run "
                             f"`warp-sph info {run_file}` to see what it is")
        units = _units_of(f)
        x = f["final"]["x"]
        dim = 1 if x.ndim == 1 else int(x.shape[1])
        meta = h.create_group("h5md")
        meta.attrs["version"] = np.array(H5MD_VERSION, dtype=np.int32)
        meta.create_group("author").attrs["name"] = _author()
        c = meta.create_group("creator")
        c.attrs["name"], c.attrs["version"] = "warp-sph", __version__
        if units["system"] == "SI":
            u = meta.create_group("modules").create_group("units")
            u.attrs["version"], u.attrs["system"] = np.array([1, 0], dtype=np.int32), "SI"
        _trajectories(h, f, units, dim)
        _walls(h, f, units, dim)
        _observables(h, f, units)
        p = h.create_group("parameters")
        for k in ("case", "scheme", "operators", "params", "run_id", "unit_system", "reference_scales"):
            if k in f.attrs:
                p.attrs[k] = h5_attr(f.attrs[k])
    return out


def _author() -> str:
    try:
        return getpass.getuser()
    except (KeyError, OSError):  # no user name (a container without a passwd entry)
        return "unknown"


def read_h5md(path: str, group: str = "fluid") -> dict:
    """The particle group `group` of an H5MD file (any writer's): ``{"step", "time", "position", <element>: value
    array, ..., "units": {element: unit}}`` for its time-dependent elements (value [n][N][...]), and
    ``"box"``: {dimension, boundary, edges}. Refuses a file that is not H5MD or lacks the group."""
    f = open_h5(path, "H5MD file")
    with f:
        if "h5md" not in f or "version" not in f["h5md"].attrs:
            raise InputError(f"{path} is not an H5MD file (no /h5md group with a version)")
        parts = f.get("particles")
        if parts is None or group not in parts:
            have = sorted(parts) if parts is not None else []
            raise InputError(f"{path} has no particle group {group!r} (it has {have})")
        g = parts[group]
        out: dict = {"units": {}}
        for name, e in g.items():
            if isinstance(e, h5py.Group) and "value" in e:
                out[name] = e["value"][()]
                out.setdefault("step", e["step"][()])
                out.setdefault("time", e["time"][()] if "time" in e else None)
                if "unit" in e["value"].attrs:
                    out["units"][name] = str(h5_attr(e["value"].attrs["unit"]))
            elif isinstance(e, h5py.Dataset):
                out[name] = e[()]
        if "box" in g:
            b = g["box"]
            out["box"] = {"dimension": int(b.attrs["dimension"]),
                          "boundary": [str(h5_attr(s)) for s in b.attrs["boundary"]],
                          "edges": b["edges"][()] if "edges" in b else None}
    return out
