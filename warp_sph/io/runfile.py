"""Run files: the results of a run in HDF5, written as the run goes and read back.

Layout "warp-sph run v2" (HDF5; "v1" files are still read):

    /                      attrs: layout, run_id, status ("running" while snapshots are being appended), case,
                                  scheme, steps, time, particles, wall_time_s, compile_time_s,
                                  particle_steps_per_s, manifest (JSON: configuration, operators, library and
                                  Warp versions, device, dtype, seed, git revision), unit_system ("SI",
                                  "nondimensional", "unstated"), reference_scales (the case's words)
    /final/<field>         the final fields (the last good state if the run failed); position3 (N, 3) and
                           <vector>_xyz (padded to 3) for viewers; every dataset has attrs dimension ("L T-1")
                           and, where the case is in SI, unit ("m s-1", H5MD syntax): io/units.py
    /snapshots/<k>/<field> fields at the output times k * output_interval (and t_end); attrs time, step
    /walls/<field>         wall particles (schemes with walls), their own block: x, position3 and the wall fields
                           of the final state
    /diagnostics/<name>    time series (t, mass, momentum, max_velocity, dt, ...)
    /errors                attrs: named errors
    /failure               attrs: step, time, particle, field, value, reason (failed runs only)
    /summary               attrs: terms compiled in, options (JSON)

Fields of float32 runs are stored as float32 (``output_dtype`` asks otherwise). A run appends each snapshot to
``<run file>.partial`` as it is taken (flushed and closed, so a killed run leaves a readable file) and renames
it over the run file once the final fields are in: the run file itself is replaced atomically. The XDMF
(``<run file without .h5>.xdmf``) is generated from the finished file's own groups just before that rename,
also when there are no snapshots (then it shows the final fields)."""

from __future__ import annotations

import contextlib
import json
import math
import os
import uuid
import warnings

import h5py
import numpy as np

from ..base.errors import InputError
from .atomic import (CHECKPOINT_LAYOUTS, RUN_LAYOUT, RUN_LAYOUTS, VIEWER_ONLY, h5_attr, jsonable, manifest, open_h5,
                     partial_path, remove_orphans, tmp_name)
from .h5md import write_h5md
from .results import RunResult
from .units import attrs_for
from .viewers import write_vtu, write_xdmf


def _store_dtype(a: np.ndarray, dtype: str | None):
    if dtype and np.issubdtype(a.dtype, np.floating):
        return a.astype(dtype)
    return a


def _position3(fields) -> np.ndarray:
    x = np.asarray(fields["x"], dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    out = np.zeros((x.shape[0], 3))
    out[:, : x.shape[1]] = x
    return out


def _dataset(g, name: str, data, units: dict | None, field: str | None = None):
    """One dataset with its dimension and (SI cases) unit attributes (those of `field` when it is a viewer copy)."""
    d = g.create_dataset(name, data=data)
    for k, v in attrs_for(units, field or name).items():
        d.attrs[k] = v
    return d


def _write_fields(g, fields: dict, dtype: str | None, units: dict | None = None) -> None:
    """A field group: each field with its dimension and unit (io/units.py), vectors padded to 3 for viewers
    (<name>_xyz), the positions as (N, 3)."""
    for name, arr in fields.items():
        a = _store_dtype(np.asarray(arr), dtype)
        _dataset(g, name, a, units)
        if name != "x" and a.ndim == 2 and 1 <= a.shape[1] <= 3:
            _dataset(g, f"{name}_xyz", np.pad(a, ((0, 0), (0, 3 - a.shape[1]))), units, name)
    if "x" in fields:
        p3 = _position3(fields)
        _dataset(g, "position3", p3.astype(dtype) if dtype else p3, units, "x")
        g.create_dataset("vertices", data=np.arange(len(p3), dtype=np.int32)[:, None])


def _read_fields(g) -> dict:
    return {k: g[k][()] for k in g if isinstance(g[k], h5py.Dataset) and k not in VIEWER_ONLY
            and not k.endswith("_xyz")}


def output_dtype(params: dict) -> str | None:
    """The stored floating type: output_dtype, or (auto) the run's dtype."""
    want = params.get("output_dtype") or "auto"
    return str(params.get("dtype") or "float64") if want == "auto" else want


class RunWriter:
    """A run file written as the run goes: ``begin()`` creates the working file (``<path>.partial``, or a
    temporary name for a one-shot write), ``snapshot()`` appends one output time (flushed and closed: readable
    after a kill), ``finish(res)`` adds the final fields, diagnostics and summary, writes the viewer files and
    renames the working file over `path`."""

    def __init__(self, path: str, res_meta: dict, dtype: str | None = None, fmt: str = "xdmf",
                 work: str | None = None, run_id: str | None = None):
        self.path = os.fspath(path)
        self.meta = res_meta  # case, scheme, operators, params
        self.dtype, self.fmt = dtype, fmt
        self.work = work or partial_path(self.path)
        self.run_id = run_id or uuid.uuid4().hex
        self.count = 0
        self.last_time = -math.inf
        self.started = False

    def begin(self, earlier: str | None = None, max_step: int | None = None, run_id: str | None = None) -> int:
        """Create the working file; with `earlier` (a run file or its .partial), copy its snapshots up to step
        `max_step` (a restart continuing that run's output). Returns the number of snapshots copied."""
        os.makedirs(os.path.dirname(os.path.abspath(self.path)), exist_ok=True)
        for p in (self.path, self.work):
            remove_orphans(p)
        if os.path.exists(self.work) and (not earlier or os.path.abspath(earlier) != os.path.abspath(self.work)) \
                and self.work.endswith(".partial"):
            warnings.warn(f"replacing {self.work}, the working file of an earlier run to {self.path} that did not "
                          f"finish (restart that run from its checkpoint with --output {self.path} to keep its "
                          f"snapshots)", stacklevel=3)
        tmp = tmp_name(self.work)
        copied = 0
        try:
            with h5py.File(tmp, "w") as f:
                self._header(f)
                s = f.create_group("snapshots")
                if earlier:
                    with h5py.File(earlier, "r") as src:
                        for _, g in sorted(src["snapshots"].items()):
                            if max_step is not None and int(g.attrs["step"]) > max_step:
                                break
                            src.copy(g, s, name=f"{copied:06d}")
                            copied += 1
                            self.last_time = float(g.attrs["time"])
            os.replace(tmp, self.work)
        finally:
            if os.path.exists(tmp):
                os.remove(tmp)
        self.count, self.started = copied, True
        return copied

    def _header(self, f) -> None:
        m = self.meta
        f.attrs["layout"] = RUN_LAYOUT
        f.attrs["run_id"] = self.run_id
        f.attrs["status"] = "running"
        for k in ("case", "scheme"):
            f.attrs[k] = str(m[k])
        f.attrs["operators"] = json.dumps(m["operators"])
        f.attrs["params"] = json.dumps(jsonable(m["params"]))
        f.attrs["manifest"] = json.dumps(jsonable(manifest(m["params"], m["operators"], m["case"], m["scheme"])))
        u = m.get("units") or {}
        f.attrs["unit_system"] = u.get("system", "unstated")
        f.attrs["reference_scales"] = u.get("scales", "")

    def snapshot(self, t: float, step: int, fields: dict) -> None:
        if not self.started:
            self.begin()
        with h5py.File(self.work, "a") as f:
            g = f["snapshots"].create_group(f"{self.count:06d}")
            g.attrs["time"] = float(t)
            g.attrs["step"] = int(step)
            _write_fields(g, fields, self.dtype, self.meta.get("units"))
            f.flush()
        self.count += 1
        self.last_time = float(t)

    def finish(self, res, walls: dict | None = None) -> str:
        if not self.started:
            self.begin()
        with h5py.File(self.work, "a") as f:
            for k in ("case", "scheme", "status"):
                f.attrs[k] = str(getattr(res, k))
            for k in ("steps", "time", "particles", "wall_time_s", "compile_time_s", "particle_steps_per_s"):
                f.attrs[k] = getattr(res, k)
            f.attrs["operators"] = json.dumps(res.operators)
            f.attrs["suspect"] = json.dumps(jsonable(res.suspect))  # the accuracy monitors' breaks ([] if none)
            f.attrs["params"] = json.dumps(jsonable(res.params))
            f.attrs["manifest"] = json.dumps(jsonable(manifest(res.params, res.operators, res.case, res.scheme)))
            for name in ("final", "walls", "diagnostics", "errors", "failure", "summary"):
                if name in f:
                    del f[name]
            units = self.meta.get("units")
            _write_fields(f.create_group("final"), res.fields, self.dtype, units)
            if walls:
                _write_fields(f.create_group("walls"), walls, self.dtype, units)
            g = f.create_group("diagnostics")
            for k, v in res.diagnostics.items():
                _dataset(g, k, np.asarray(v, dtype=np.float64), units)
            g = f.create_group("errors")
            for k, v in res.errors.items():
                g.attrs[k] = float(v)
            if res.failure:
                g = f.create_group("failure")
                for k, v in res.failure.items():
                    g.attrs[k] = v
            f.create_group("summary").attrs["json"] = json.dumps(jsonable(res.summary))
        if self.fmt != "none":
            write_xdmf(self.path, source=self.work)
        if self.fmt == "vtu":
            write_vtu(self.path, source=self.work)
        if self.fmt == "h5md":
            write_h5md(self.path, source=self.work)
        os.replace(self.work, self.path)
        return self.path

    def abandon(self) -> None:
        with contextlib.suppress(OSError):
            os.remove(self.work)


def write_result(res, path: str, snapshots=None, xdmf: bool = True, fmt: str = "xdmf", dtype: str | None = None,
                 walls: dict | None = None) -> str:
    """Write a RunResult (and optional snapshots [(time, step, {field: array})]) to HDF5 in one atomic step, with
    the XDMF (and, fmt="vtu", the VTU series) beside it; the fields carry the units of ``res.units``. Returns
    the path."""
    path = os.fspath(path)
    dtype = dtype if dtype is not None else output_dtype(res.params)
    w = RunWriter(path, {"case": res.case, "scheme": res.scheme, "operators": res.operators, "params": res.params,
                         "units": res.units},
                  dtype, fmt if xdmf else "none", work=tmp_name(path))
    try:
        for t, step, fields, *_ in snapshots or []:
            w.snapshot(t, step, fields)
        w.finish(res, walls)
    finally:
        w.abandon()
    return path


def read_result(path: str):
    """Read a run file back into a RunResult (``.snapshots`` holds [(time, step, fields)], ``.walls`` the wall
    particles' fields where the scheme has walls). A working file (``.partial``) of a run still going or
    killed reads too: its status is "running" and it holds the snapshots taken so far."""
    f = open_h5(path, "run file")
    with f:
        layout = h5_attr(f.attrs.get("layout"))
        if layout not in RUN_LAYOUTS:
            raise InputError(f"{path} is not a warp-sph run file (layout {layout!r})")
        res = RunResult(case=str(h5_attr(f.attrs["case"])), scheme=str(h5_attr(f.attrs["scheme"])),
                        operators=json.loads(f.attrs["operators"]), params=json.loads(f.attrs["params"]),
                        status=str(h5_attr(f.attrs.get("status", "running"))))
        for k in ("steps", "particles"):
            setattr(res, k, int(f.attrs.get(k, 0)))
        for k in ("time", "wall_time_s", "compile_time_s", "particle_steps_per_s"):
            setattr(res, k, float(f.attrs.get(k, float("nan"))))
        res.fields = _read_fields(f["final"]) if "final" in f else {}
        res.walls = _read_fields(f["walls"]) if "walls" in f else {}
        res.diagnostics = {k: f["diagnostics"][k][()] for k in f["diagnostics"]} if "diagnostics" in f else {}
        res.errors = {k: float(v) for k, v in f["errors"].attrs.items()} if "errors" in f else {}
        res.failure = ({k: h5_attr(v) for k, v in f["failure"].attrs.items()} if "failure" in f else None)
        res.summary = json.loads(f["summary"].attrs["json"]) if "summary" in f else {}
        res.suspect = json.loads(f.attrs.get("suspect", "[]"))
        res.snapshots = [(float(g.attrs["time"]), int(g.attrs["step"]), _read_fields(g))
                         for _, g in sorted(f["snapshots"].items())] if "snapshots" in f else []
        res.manifest = json.loads(f.attrs["manifest"])
        res.run_id = str(h5_attr(f.attrs.get("run_id", "")))
        res.units = _read_units(f)
    return res


def _read_units(f) -> dict:
    """The units record of a run file (the inverse of what RunWriter stores; empty dimensions for files written
    before units were recorded)."""
    dims = {}
    for gname in ("diagnostics", "walls", "final"):
        for k, d in (f[gname].items() if gname in f else ()):
            if isinstance(d, h5py.Dataset) and "dimension" in d.attrs and k not in VIEWER_ONLY:
                dims[k] = str(h5_attr(d.attrs["dimension"]))
    return {"system": str(h5_attr(f.attrs.get("unit_system", "unstated"))),
            "scales": str(h5_attr(f.attrs.get("reference_scales", ""))), "dimensions": dims}


def run_file_id(path: str) -> str | None:
    """The run_id of a run file or working file (None if it is not a readable run file)."""
    try:
        with h5py.File(path, "r") as f:
            return str(h5_attr(f.attrs.get("run_id", ""))) or None
    except (OSError, ValueError, RuntimeError):
        return None


def info(path: str) -> dict:
    """A summary of a run, checkpoint or study file."""
    f = open_h5(path)
    with f:
        layout = str(h5_attr(f.attrs.get("layout", "")))
        out = {"file": path, "layout": layout}
        if layout in RUN_LAYOUTS:
            out.update({k: h5_attr(f.attrs[k]) for k in ("case", "scheme", "status", "steps", "time", "particles",
                                                       "wall_time_s") if k in f.attrs})
            out["operators"] = json.loads(f.attrs["operators"])
            out["errors"] = {k: float(v) for k, v in f["errors"].attrs.items()} if "errors" in f else {}
            out["fields"] = sorted(_read_fields(f["final"])) if "final" in f else []
            out["unit_system"] = str(h5_attr(f.attrs.get("unit_system", "unstated")))
            out["snapshots"] = len(f["snapshots"]) if "snapshots" in f else 0
            if "snapshots" in f and len(f["snapshots"]):
                times = [float(g.attrs["time"]) for _, g in sorted(f["snapshots"].items())]
                out["snapshot_times"] = [times[0], times[-1]]
            if "walls" in f:
                out["wall_particles"] = int(f["walls/x"].shape[0])
            if "failure" in f:
                out["failure"] = {k: h5_attr(v) for k, v in f["failure"].attrs.items()}
            if json.loads(f.attrs.get("suspect", "[]")):
                out["suspect"] = [b["reason"] for b in json.loads(f.attrs["suspect"])]
            m = json.loads(f.attrs["manifest"])
            out.update({k: m.get(k) for k in ("warp_sph", "warp", "device", "dtype", "git_revision")})
        elif layout in CHECKPOINT_LAYOUTS:
            out.update({"case": str(h5_attr(f.attrs["case"])), "scheme": str(h5_attr(f.attrs["scheme"])),
                        "time": float(f["clock"][0]), "steps": int(f.attrs["counter"]),
                        "operators": json.loads(f.attrs["operators"])})
            if "manifest" in f.attrs:
                m = json.loads(f.attrs["manifest"])
                out.update({k: m.get(k) for k in ("warp_sph", "device", "dtype", "git_revision")})
        elif layout.startswith("warp-sph study"):
            out["rows"] = int(f["rows/key"].shape[0])
            m = json.loads(f.attrs["manifest"])
            out.update({k: m.get(k) for k in ("warp_sph", "warp", "git_revision")})
        else:
            raise InputError(f"{path} is not a warp-sph file (layout {layout!r})")
    return out
