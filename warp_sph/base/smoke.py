"""The smoke mode: WARP_SPH_SMOKE=N (an integer >= 1) makes every time-stepped run stop after at most N steps,
every study keep its first two resolutions with one repeat, every stability map its first two values and every
verification two refinement levels, so that
a command or script runs as written in seconds (scripts with loops of their own, such as an optimiser's, read
``smoke_steps()`` to shorten them) (the test suite runs every code
block of README.md and docs/ this way). Unset or 0: off. The results of a smoke run are not results."""

from __future__ import annotations

import os

from .errors import InputError

VARIABLE = "WARP_SPH_SMOKE"


def smoke_steps() -> int:
    """The step cap of the smoke mode (0: off)."""
    text = os.environ.get(VARIABLE, "").strip()
    if not text:
        return 0
    try:
        n = int(text)
    except ValueError:
        raise InputError(f"{VARIABLE}={text!r}: give a number of steps (an integer >= 1), or unset it") from None
    if n < 0:
        raise InputError(f"{VARIABLE}={text!r}: give a number of steps (an integer >= 1), or unset it")
    return n


def smoke_list(values: list, keep: int = 2) -> list:
    """The first `keep` values in the smoke mode, all of them otherwise."""
    return list(values)[:keep] if smoke_steps() else list(values)
