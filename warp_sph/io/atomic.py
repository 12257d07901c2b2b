"""Files written so that nothing asked is lost and nothing not asked is replaced.

Every write goes to ``<target>.tmp-<pid>`` and is renamed over the target (:func:`atomic_path`,
:func:`atomic_h5`, :func:`write_text_atomic`), so a killed write leaves the previous file intact; the next write
to the same target removes such orphans (:func:`remove_orphans`). Also here: the layouts' names, the companion
paths of a run file (XDMF, partial, PVD), strict-JSON conversion (:func:`jsonable`) and the one manifest of what
produced a file (:func:`manifest`)."""

from __future__ import annotations

import contextlib
import glob
import math
import os
import platform
import sys
import tempfile
import time

import h5py
import numpy as np
import warp as wp

from .._version import __version__, git_revision
from ..base.errors import InputError

RUN_LAYOUT = "warp-sph run v2"


RUN_LAYOUTS = ("warp-sph run v1", RUN_LAYOUT)


CHECKPOINT_LAYOUT = "warp-sph checkpoint v2"


CHECKPOINT_LAYOUTS = ("warp-sph checkpoint v1", CHECKPOINT_LAYOUT)


VIEWER_ONLY = ("position3", "vertices")


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_orphans(path: str) -> list:
    """Remove ``<path>.tmp-<pid>`` files left by a killed write to `path` (their process is gone)."""
    removed = []
    for tmp in glob.glob(glob.escape(os.fspath(path)) + ".tmp-*"):
        suffix = tmp.rsplit(".tmp-", 1)[1]
        if suffix.isdigit() and not _pid_alive(int(suffix)):
            with contextlib.suppress(OSError):
                os.remove(tmp)
                removed.append(tmp)
    return removed


def tmp_name(path: str) -> str:
    return f"{os.fspath(path)}.tmp-{os.getpid()}"


@contextlib.contextmanager
def atomic_path(path: str):
    """A temporary name to write `path` under; renamed over `path` when the block completes, removed if not."""
    path = os.fspath(path)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    remove_orphans(path)
    tmp = tmp_name(path)
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


@contextlib.contextmanager
def atomic_h5(path: str):
    """An h5py.File written under a temporary name and renamed over `path` only when complete."""
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as f:
            yield f


def write_text_atomic(path: str, text: str) -> str:
    with atomic_path(path) as tmp:
        with open(tmp, "w") as fh:
            fh.write(text)
    return path


def check_writable(path: str, creates_folder: bool = False) -> None:
    """Refuse, before anything runs, a path the run could not write at its end: a directory, a path under a
    file, a folder that does not exist (creates_folder: its folder is one the command makes, e.g. a study's --out,
    with its parents: then the nearest existing one must be a writable folder), a folder without write permission
    (``cannot write PATH: reason``). Creates nothing that stays."""
    path = os.fspath(path)
    if not path:
        return
    if os.path.isdir(path):
        raise InputError(f"cannot write {path}: it is a directory")
    d = os.path.dirname(os.path.abspath(path))
    a = d
    while creates_folder and not os.path.exists(a):  # the command makes its folder, parents included (mkdir -p)
        a = os.path.dirname(a)
    if not os.path.exists(a):
        raise InputError(f"cannot write {path}: the folder {a} does not exist; create it first (mkdir -p {a}) or "
                         f"choose an existing folder")
    if not os.path.isdir(a):
        raise InputError(f"cannot write {path}: {a} is a file, not a directory")
    try:
        fd, probe = tempfile.mkstemp(prefix=".warp-sph-probe-", dir=a)
        os.close(fd)
        os.remove(probe)
    except OSError as exc:
        raise InputError(f"cannot write {path}: {exc.strerror or exc} ({a})") from None


def xdmf_path(path: str) -> str:
    return os.path.splitext(os.fspath(path))[0] + ".xdmf"


def partial_path(path: str) -> str:
    return os.fspath(path) + ".partial"


def pvd_path(path: str) -> str:
    return os.path.splitext(os.fspath(path))[0] + ".pvd"


def h5md_path(path: str) -> str:
    return os.path.splitext(os.fspath(path))[0] + ".h5md"


def companion_paths(path: str, fmt: str = "xdmf") -> list:
    """The files written beside a run file: the working file, the XDMF and, for VTU, the .pvd series, for H5MD
    the .h5md file."""
    out = [partial_path(path), xdmf_path(path)]
    if fmt == "vtu":
        out.append(pvd_path(path))
    if fmt == "h5md":
        out.append(h5md_path(path))
    return out


def open_h5(path: str, what: str = "file"):
    """h5py.File(path, "r"), with one message for anything that is not a readable HDF5 file."""
    if not os.path.exists(path):
        raise InputError(f"no such {what}: {path}")
    if os.path.isdir(path):
        raise InputError(f"{path} is a directory, not an HDF5 {what}")
    try:
        return h5py.File(path, "r")
    except (OSError, ValueError, RuntimeError) as exc:
        size = os.path.getsize(path)
        why = "empty file" if size == 0 else ("no HDF5 signature" if not h5py.is_hdf5(path) else str(exc).split(
            "(")[0].strip().rstrip(")"))
        raise InputError(f"{path}: corrupt or truncated HDF5 file ({why}); it cannot be read") from None


def h5_attr(v):
    if isinstance(v, bytes):
        return v.decode()
    return v.item() if hasattr(v, "item") else v


def jsonable(v):
    """A structure json.dumps writes as strict JSON: numpy values as Python ones, NaN and infinities as None,
    tuples as lists, anything else as its str."""
    if isinstance(v, dict):
        return {str(k): jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return jsonable(v.tolist())
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v) if math.isfinite(v) else None
    if v is None or isinstance(v, str):
        return v
    return str(v)


_jsonable = jsonable


def environment() -> dict:
    """What produced a file, as every manifest records it: the library, Warp, numpy and Python versions, the
    platform and machine, the git revision and the time."""
    return {"warp_sph": __version__, "warp": wp.__version__, "numpy": np.__version__,
            "python": sys.version.split()[0], "platform": platform.platform(),
            "machine": platform.processor() or platform.machine(), "git_revision": git_revision(),
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")}


def manifest(params: dict, operators: dict, case: str, scheme: str) -> dict:
    """The manifest of a run (run files, checkpoints): its configuration and :func:`environment`."""
    return {"case": case, "scheme": scheme, "operators": operators, "params": params, "device": params.get("device"),
            "dtype": params.get("dtype"), "seed": params.get("seed"), **environment()}


def study_manifest(config: dict) -> dict:
    """The manifest of a study or stability map: :func:`environment` and the full configuration."""
    return {**environment(), "config": config}
