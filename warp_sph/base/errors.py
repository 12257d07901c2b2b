"""One error type for bad input, with helpers that name the problem and the fix."""

from __future__ import annotations

import difflib
from collections.abc import Iterable

import numpy as np


class InputError(ValueError):
    """Raised for invalid user input, before any kernel is compiled or launched."""


class RestartWarning(UserWarning):
    """A restart whose operators or numerical parameters differ from its checkpoint's (recorded in the result)."""


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C during a run: raised after the run loop stopped cleanly at the last completed chunk and, where
    checkpointing is on, wrote a final checkpoint (``checkpoint``) that ``--restart`` continues from."""

    def __init__(self, time: float, step: int, checkpoint: str = "", partial: str = ""):
        self.time, self.step, self.checkpoint, self.partial = float(time), int(step), checkpoint, partial
        super().__init__(self.message())

    def message(self) -> str:
        """What the command line prints: where the run stopped and how to resume it (or why it cannot be)."""
        msg = f"interrupted at t = {self.time:.6g} (step {self.step})"
        if self.checkpoint:
            msg += f", resume with --restart {self.checkpoint}"
        else:
            msg += "; nothing to resume from (run with --checkpoint FILE to make a run resumable)"
        if self.partial:
            msg += f"; the snapshots taken so far are in {self.partial}"
        return msg


class ConvergenceError(RuntimeError):
    """An iterative solve of the library (e.g. a row-sum correction) did not reach its tolerance."""


def unknown_name(kind: str, name: object, valid: Iterable[str]) -> InputError:
    """An error for an unknown registry name, listing the valid ones and the closest match."""
    valid = sorted(valid)
    msg = f"unknown {kind} {name!r}; available: {', '.join(valid) if valid else '(none registered)'}"
    close = difflib.get_close_matches(str(name), valid, n=1, cutoff=0.6)
    if close:
        msg += f". Did you mean {close[0]!r}?"
    return InputError(msg)


def check_choice(name: str, value, allowed: tuple) -> None:
    """Refuse a value outside a fixed set of options: "<name> must be 'a', 'b' or 'c', got <value>"."""
    if value not in allowed:
        options = ", ".join(repr(a) for a in allowed[:-1]) + f" or {allowed[-1]!r}" if len(allowed) > 1 \
            else repr(allowed[0])
        raise InputError(f"{name} must be {options}, got {value!r}")


def check_support(h, spacing, support: float, what: str = "particle") -> None:
    """Refuse a resolution too coarse for the kernel: the support R h must reach past the particle spacing."""
    h = np.broadcast_to(np.asarray(h, dtype=float), np.shape(spacing))
    bad = np.nonzero(support * h <= np.asarray(spacing, dtype=float))[0] if np.ndim(spacing) else \
        ([0] if support * float(h) <= float(spacing) else [])
    if len(bad):
        k = int(bad[0])
        hk = float(np.ravel(h)[k]) if np.ndim(h) else float(h)
        sk = float(np.ravel(spacing)[k]) if np.ndim(spacing) else float(spacing)
        raise InputError(f"resolution too coarse for the kernel support: {what} {k} has h = {hk:.4g} and spacing "
                         f"{sk:.4g}, so its support {support:g} h reaches no neighbour; use h >= {1.2 * sk:.4g} "
                         f"(h/dx = 1.2-1.5 is typical)")
