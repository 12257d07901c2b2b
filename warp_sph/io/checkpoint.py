"""Checkpoints: the full state of a run and where its loop stands, checked on load.

Layout "warp-sph checkpoint v2": /state/<array> (every device array of the state, ghosts included), /clock,
/diagnostics, attrs case, scheme, operators, params, loop (JSON: where the run loop stands), counter, run_id,
output (the run file of the run that wrote it), sha256 (of every array and attribute that a restart reads);
datasets carry the HDF5 fletcher32 checksum too. A corrupted checkpoint is refused on load."""

from __future__ import annotations

import hashlib
import json
import os

import numpy as np

from ..base.errors import InputError
from .atomic import CHECKPOINT_LAYOUT, CHECKPOINT_LAYOUTS, atomic_h5, h5_attr, jsonable, manifest, open_h5


#: state arrays a checkpoint may lack, and why a restart can do without them
OPTIONAL_STATE = {"order": "written before the slot order was kept: the set-up's order stands",
                  "neighbour_list_x_ref": "written without a neighbour list: the list refills at the first build",
                  "neighbour_list_x_grid": "written where the list's grid is rebuilt with it (the CPU, the own cells)",
                  "neighbour_list_drift": "idem: the list is refilled from the grid of its reference positions"}

#: what a state array a checkpoint lacks is set to (OPTIONAL_STATE; default: left as the set-up made it)
OPTIONAL_FILL = {"neighbour_list_drift": -1}


def _digest(arrays: dict, attrs: dict) -> str:
    """SHA-256 of every array (name, dtype, shape, bytes) and attribute a restart reads."""
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(np.asarray(arrays[name]))
        h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    h.update(json.dumps(attrs, sort_keys=True).encode())
    return h.hexdigest()


def _dataset(g, name: str, data) -> None:
    a = np.asarray(data)
    if a.size:
        g.create_dataset(name, data=a, fletcher32=True, chunks=a.shape)
    else:
        g.create_dataset(name, data=a)


def write_checkpoint(path: str, case: str, scheme: str, operators: dict, params: dict, state: dict, clock,
                     counter: int, diagnostics: dict, loop: dict | None = None, run_id: str = "",
                     output: str = "", device: str | None = None) -> str:
    arrays = {f"state/{k}": np.asarray(v) for k, v in state.items()}
    arrays["clock"] = np.asarray(clock)
    arrays.update({f"diagnostics/{k}": np.asarray(v, dtype=np.float64) for k, v in diagnostics.items()})
    attrs = {"case": case, "scheme": scheme, "operators": json.dumps(operators), "params": json.dumps(jsonable(params)),
             "counter": int(counter), "loop": json.dumps(jsonable(loop or {})), "run_id": run_id, "output": output}
    with atomic_h5(path) as f:
        f.attrs["layout"] = CHECKPOINT_LAYOUT
        for k, v in attrs.items():
            f.attrs[k] = v
        m = manifest(params, operators, case, scheme)
        if device:
            m["device"] = device
        f.attrs["manifest"] = json.dumps(jsonable(m))
        f.create_group("state")
        f.create_group("diagnostics")
        for k, a in arrays.items():
            _dataset(f, k, a)
        f.attrs["sha256"] = _digest(arrays, attrs)
    return path


_CHECKPOINT_CACHE: dict = {}


def read_checkpoint(path: str) -> dict:
    """The checkpoint's contents, verified: a file that is not HDF5, truncated, or whose arrays do not match
    their checksums is refused with an InputError. (The last verified read is cached, keyed by the file's
    size and modification time, so that a restart reads it once.)"""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise InputError(f"restart file {path!r} not found")
    st = os.stat(path)
    key = (os.path.abspath(path), st.st_size, st.st_mtime_ns)
    if _CHECKPOINT_CACHE.get("key") == key:
        return _CHECKPOINT_CACHE["value"]
    f = open_h5(path, "checkpoint")
    try:
        with f:
            layout = h5_attr(f.attrs.get("layout"))
            if layout not in CHECKPOINT_LAYOUTS:
                raise InputError(f"{path} is not a warp-sph checkpoint (layout {layout!r}); write one with "
                                 f"--checkpoint FILE")
            arrays = {f"state/{k}": f["state"][k][()] for k in f["state"]}
            arrays["clock"] = f["clock"][()]
            arrays.update({f"diagnostics/{k}": f["diagnostics"][k][()] for k in f["diagnostics"]})
            attrs = {k: h5_attr(f.attrs[k]) for k in ("case", "scheme", "operators", "params", "counter")}
            if layout == CHECKPOINT_LAYOUT:
                attrs.update({k: h5_attr(f.attrs[k]) for k in ("loop", "run_id", "output")})
                stored = h5_attr(f.attrs.get("sha256", ""))
                if stored != _digest(arrays, attrs):
                    raise InputError(f"checkpoint {path} is corrupt: its contents do not match their checksum; "
                                     f"restart from an earlier checkpoint or rerun")
    except InputError:
        raise
    except (OSError, KeyError, ValueError, RuntimeError, TypeError) as exc:
        raise InputError(f"checkpoint {path} is corrupt: {exc} (corrupt or truncated HDF5 file); restart from an "
                         f"earlier checkpoint or rerun") from None
    try:
        value = {"case": str(attrs["case"]), "scheme": str(attrs["scheme"]),
                 "operators": json.loads(attrs["operators"]), "params": json.loads(attrs["params"]),
                 "state": {k[6:]: v for k, v in arrays.items() if k.startswith("state/")}, "clock": arrays["clock"],
                 "counter": int(attrs["counter"]),
                 "diagnostics": {k[12:]: list(v) for k, v in arrays.items() if k.startswith("diagnostics/")},
                 "loop": json.loads(attrs.get("loop") or "{}"), "run_id": str(attrs.get("run_id") or ""),
                 "output": str(attrs.get("output") or "")}
    except (ValueError, TypeError) as exc:
        raise InputError(f"checkpoint {path} is corrupt: {exc}") from None
    _CHECKPOINT_CACHE.update(key=key, value=value)
    return value
