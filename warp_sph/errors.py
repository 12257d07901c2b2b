"""One error type for bad input, with helpers that name the problem and the fix."""

from __future__ import annotations

import difflib
from collections.abc import Iterable


class InputError(ValueError):
    """Raised for invalid user input, before any kernel is compiled or launched."""


class NumericalFailure(RuntimeError):
    """Raised (or recorded) when a computation produces non-finite or out-of-bounds values."""


def unknown_name(kind: str, name: object, valid: Iterable[str]) -> InputError:
    """An error for an unknown registry name, listing the valid ones and the closest match."""
    valid = sorted(valid)
    msg = f"unknown {kind} {name!r}; available: {', '.join(valid) if valid else '(none registered)'}"
    close = difflib.get_close_matches(str(name), valid, n=1, cutoff=0.6)
    if close:
        msg += f". Did you mean {close[0]!r}?"
    return InputError(msg)
