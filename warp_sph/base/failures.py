# NOTE: no `from __future__ import annotations` here: Warp must evaluate kernel annotations.
"""The failure record every scheme shares, and the block reductions of device-side checks.

:class:`FailureRecord` keeps, per particle, the first failing step with its code, time and value; the codes are
one table (:data:`FAILURES`) of field and reason shared by all schemes (:func:`register_failure` adds a scheme's
own), and a scheme's health kernel records with :func:`failure_recorder`. Reductions over particles run in blocks
of :data:`BLOCK` (:func:`blocks`), so that the host reads one value per block, never one per particle."""

import enum
import functools

import numpy as np
import warp as wp

from .config import warp_dtype

#: threads per block of the block reductions (failure checks, the clock's dt); :func:`blocks` counts the blocks
BLOCK = 256


def blocks(n: int) -> int:
    """The number of :data:`BLOCK`-sized blocks that cover `n` items (rounded up)."""
    return (n + BLOCK - 1) // BLOCK


class Failure(enum.IntEnum):
    """Failure codes of the health kernels (0: healthy)."""

    NONFINITE_POSITION = 1
    NONFINITE_VELOCITY = 2
    DENSITY_BOUNDS = 3
    LEFT_DOMAIN = 4
    NONFINITE_DEPTH = 5
    NONFINITE_DISCHARGE = 6
    NEGATIVE_DEPTH = 7
    NONPOSITIVE_WEIGHT = 8


#: code -> (field, reason), for every scheme; a reason may name run parameters in braces (the thresholds a
#: health kernel was given), filled in when the failure is reported
FAILURES = {
    Failure.NONFINITE_POSITION: ("position", "non-finite"),
    Failure.NONFINITE_VELOCITY: ("velocity", "non-finite"),
    Failure.DENSITY_BOUNDS: ("density", "density outside [{fail_density_below:g}, {fail_density_above:g}] rho0"),
    Failure.LEFT_DOMAIN: ("position", "particle left the domain"),
    Failure.NONFINITE_DEPTH: ("depth", "non-finite"),
    Failure.NONFINITE_DISCHARGE: ("discharge", "non-finite"),
    Failure.NEGATIVE_DEPTH: ("depth", "{depth_floor_reason}"),
    Failure.NONPOSITIVE_WEIGHT: ("weight", "non-positive weight"),
}


#: what a reason's parameters read where a run does not give them (today's thresholds)
REASON_DEFAULTS = {"fail_density_below": 0.5, "fail_density_above": 2.0, "fail_depth_below": 0.0}


def failure_reason(code: int, params: dict | None = None) -> tuple:
    """(field, reason) of a failure code, the reason's parameters filled in from the run's `params`."""
    fld, why = FAILURES[int(code)]
    if "{" in why:
        values = dict(REASON_DEFAULTS)
        values.update({k: v for k, v in (params or {}).items() if k in REASON_DEFAULTS and v is not None})
        floor = float(values["fail_depth_below"])
        values["depth_floor_reason"] = "negative depth" if floor == 0.0 else f"depth below {floor:g}"
        try:
            why = why.format(**values)
        except (KeyError, ValueError, IndexError):
            pass
    return fld, why


def register_failure(field: str, reason: str) -> int:
    """The code of a failure (field, reason) for a scheme's health kernel: an existing one, or a new code added to
    the one table of failures (third-party schemes report their own fields this way)."""
    for code, v in FAILURES.items():
        if v == (field, reason):
            return int(code)
    code = max(int(c) for c in FAILURES) + 1
    FAILURES[code] = (field, reason)
    return code


@functools.cache
def failure_recorder(dtype: str):
    """wp.func recording, once per particle, the first failing step: its code, time and value (the health
    kernels of every scheme call it; the run loop reads the arrays back)."""
    T = warp_dtype(dtype)

    @wp.func
    def record_failure(i: int, code: int, value: T, clock: wp.array(dtype=T), counter: wp.array(dtype=wp.int32),
                       fail_step: wp.array(dtype=wp.int32), fail_code: wp.array(dtype=wp.int32),
                       fail_time: wp.array(dtype=T), fail_value: wp.array(dtype=T)):
        if code != 0:
            fail_step[i] = counter[0]
            fail_code[i] = code
            fail_time[i] = clock[0]
            fail_value[i] = value

    return record_failure


@functools.cache
def first_failure_kernel():
    """out[b] = the smallest nonzero fail_step of block b (INT32_MAX if none): the run loop reads nb ints per
    chunk instead of the whole per-particle record."""

    @wp.kernel(enable_backward=False, module="unique")
    def first_failure(fail_step: wp.array(dtype=wp.int32), n: int, out: wp.array(dtype=wp.int32)):
        b = wp.tid()
        start = b * BLOCK
        end = wp.min(start + BLOCK, n)
        m = int(2147483647)
        for k in range(start, end):
            s = fail_step[k]
            if s > 0:
                m = wp.min(m, s)
        out[b] = m

    return first_failure


class FailureRecord:
    """Per particle, the first failing step, its code, time and value (device arrays the health kernels write)."""

    def __init__(self, dtype: str, device: str, n: int):
        T = warp_dtype(dtype)
        self.n, self.device = int(n), device
        self.step = wp.zeros(n, dtype=wp.int32, device=device)
        self.code = wp.zeros(n, dtype=wp.int32, device=device)
        self.time = wp.zeros(n, dtype=T, device=device)
        self.value = wp.zeros(n, dtype=T, device=device)
        self._first = wp.zeros(blocks(n), dtype=wp.int32, device=device)

    @property
    def arrays(self) -> tuple:
        """(step, code, time, value): the arguments a health kernel passes to the recorder."""
        return self.step, self.code, self.time, self.value

    def first(self, params: dict | None = None) -> dict | None:
        """The earliest failure (slot, step, time, field, value, reason), or None: nb ints are read per call, the
        whole record only when a particle failed. `params` (the run's) fill in the thresholds a reason names."""
        wp.launch(first_failure_kernel(), dim=self._first.shape[0], inputs=[self.step, self.n, self._first],
                  device=self.device)
        if int(self._first.numpy().min()) == np.iinfo(np.int32).max:
            return None
        seen = self.step.numpy()
        k = int(np.argmin(np.where(seen > 0, seen, np.iinfo(np.int32).max)))
        fld, why = failure_reason(int(self.code.numpy()[k]), params)
        return {"slot": k, "step": int(seen[k]), "time": float(self.time.numpy()[k]), "field": fld,
                "value": float(self.value.numpy()[k]), "reason": why}
