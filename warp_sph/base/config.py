"""dtype and device resolution shared by every entry point."""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile

import numpy as np
import warp as wp

from .errors import InputError

_DTYPES = {"float32": (wp.float32, np.float32), "float64": (wp.float64, np.float64)}
_initialised = False

#: what Warp's native library prints at start-up on a machine without a CUDA driver
CUDA_DRIVER_WARNING = "Could not find or load the NVIDIA CUDA driver"


@contextlib.contextmanager
def _without_cuda_driver_warning():
    """Run a block with the process's stderr (file descriptor 2, where Warp's native code prints) captured,
    then pass on everything it printed except the CUDA-driver warning."""
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError, AttributeError):
        yield
        return
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            text = tmp.read().decode(errors="replace")
            kept = "".join(line for line in text.splitlines(True) if CUDA_DRIVER_WARNING not in line)
            if kept:
                sys.stderr.write(kept)
                sys.stderr.flush()


def wants_cuda(device=None) -> bool:
    name = DEFAULT_DEVICE if device is None else str(device)
    return name.lower().startswith("cuda")


def init(device=None) -> None:
    """Initialise Warp once, quietly (Warp's log level raised to warnings unless WARP_SPH_VERBOSE=1; the kernel
    cache stays on). Where no CUDA device is asked for (`device`,
    else $WARP_SPH_DEVICE), the native library's "Could not find or load the NVIDIA CUDA driver" warning of a
    CPU-only machine is not shown: it is printed at start-up whether or not CUDA is wanted, and says nothing
    about a CPU run. WARP_SPH_VERBOSE=1 shows it."""
    global _initialised
    if not _initialised:
        # quiet by default: Warp's module-load messages only with WARP_SPH_VERBOSE=1 (set when the library is first
        # used, not when it is imported)
        if not os.environ.get("WARP_SPH_VERBOSE"):
            wp.config.log_level = max(wp.config.log_level, wp.LOG_WARNING)
        if wants_cuda(device) or os.environ.get("WARP_SPH_VERBOSE"):
            wp.init()
        else:
            with _without_cuda_driver_warning():
                wp.init()
        _initialised = True


def resolve_dtype(dtype) -> str:
    """Normalise 'float32'/'float64', numpy or Warp float types, to the canonical name."""
    if isinstance(dtype, str):
        key = dtype.lower()
    elif dtype in (wp.float32, wp.float64):
        key = "float32" if dtype is wp.float32 else "float64"
    else:
        try:
            key = np.dtype(dtype).name
        except TypeError:
            key = repr(dtype)
    if key not in _DTYPES:
        raise InputError(f"unsupported dtype {dtype!r}; use 'float32' (speed) or 'float64' (identities, reference "
                         f"runs)")
    return key


def warp_dtype(dtype) -> type:
    return _DTYPES[resolve_dtype(dtype)][0]


def numpy_dtype(dtype) -> type:
    """The numpy scalar type (``np.float32`` or ``np.float64``) of a dtype given as accepted by
    :func:`resolve_dtype`.

    Raises:
        InputError: not float32 or float64.
    """
    return _DTYPES[resolve_dtype(dtype)][1]


#: The device used where none is named: "cpu" unless the environment variable WARP_SPH_DEVICE says
#: otherwise (e.g. WARP_SPH_DEVICE=cuda runs the whole test suite on the GPU).
DEFAULT_DEVICE = os.environ.get("WARP_SPH_DEVICE", "cpu")


def resolve_device(device=None) -> str:
    """Check that a Warp device exists and return its alias ('cpu', 'cuda:0', ...)."""
    init(device)
    name = DEFAULT_DEVICE if device is None else str(device)
    dev = None
    if not (name.lower().startswith("cuda") and not wp.is_cuda_available()):  # (asking Warp prints raw errors)
        try:
            dev = wp.get_device(name)
        except Exception:
            dev = None
    if dev is None:
        available = [d.alias for d in wp.get_devices()]
        why = " (no CUDA driver or GPU on this machine)" if name.lower().startswith("cuda") and \
            not wp.is_cuda_available() else ""
        raise InputError(f"unknown or unavailable device {name!r}{why}; available here: {', '.join(available)}")
    return dev.alias
