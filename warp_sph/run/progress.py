"""What the run loop keeps and reports while it runs: where a run stands, the progress line, Ctrl-C as a request to
stop, the loop's result and the wall fields."""

from __future__ import annotations

import contextlib
import logging
import math
import signal
import sys
import threading
import time
from dataclasses import dataclass, field

import numpy as np

log = logging.getLogger("warp_sph")


@dataclass
class LoopResult:
    status: str
    failure: dict | None
    fields: dict  # the last good fields
    time: float
    steps: int
    loop_time_s: float
    steps_run: int = 0
    snapshots: list = field(default_factory=list)


def wall_fields(s) -> dict | None:
    """The wall particles' fields of a solver, in the set-up's order (None for a scheme without walls): the
    solver's own ``wall_fields()`` where it has one, else read from its public arrays (``x``, ``v``, ``rho``,
    ``p``, ``m``, ``h`` with ``nf`` fluid and ``nw`` wall slots, sorted by ``cells``)."""
    own = getattr(s, "wall_fields", None)
    if callable(own):
        return own()
    nf, nw = int(getattr(s, "nf", 0) or 0), int(getattr(s, "nw", 0) or 0)
    if nw <= 0 or getattr(s, "x", None) is None:
        return None
    cells = getattr(s, "cells", None)
    order = cells.order_numpy() if cells is not None else None

    def user(a):
        full = a.numpy()
        if cells is not None:
            full = cells.to_user(full, order)
        return full[nf: nf + nw].astype(np.float64)

    dim = int(getattr(s, "dim", 3))
    out = {"x": user(s.x)[:, :dim]}
    if getattr(s, "v", None) is not None:
        out["velocity"] = user(s.v)[:, :dim]
    rho0 = getattr(getattr(s, "setup", None), "rho0", None)
    if getattr(s, "rho", None) is not None and rho0 is not None:
        out["density"] = rho0 + user(s.rho)
    for name, attr in (("pressure", "p"), ("mass", "m"), ("smoothing_length", "h")):
        if getattr(s, attr, None) is not None:
            out[name] = user(getattr(s, attr))
    return out


def format_seconds(t: float) -> str:
    if not math.isfinite(t):
        return "?"
    t = int(round(t))
    return f"{t // 3600}:{t // 60 % 60:02d}:{t % 60:02d}" if t >= 3600 else f"{t // 60}:{t % 60:02d}"


class Progress:
    """One progress line on stderr: elapsed time, % done and an ETA; rewritten in place on a terminal, a new
    line every few seconds otherwise (a log file)."""

    def __init__(self, enabled: bool, stream=None):
        self.on = bool(enabled)
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.t0 = time.perf_counter()
        self.last = -1e30
        self.shown = False

    def update(self, label: str, frac: float, force: bool = False) -> None:
        if not self.on:
            return
        now = time.perf_counter()
        if not force and now - self.last < (0.5 if self.tty else 5.0):
            return
        self.last = now
        el = now - self.t0
        frac = min(max(frac, 0.0), 1.0)
        eta = el * (1 - frac) / frac if frac > 0 else float("nan")
        line = f"{label}, elapsed {format_seconds(el)}, ETA {format_seconds(eta)}"
        self.stream.write(f"\r{line}   " if self.tty else line + "\n")
        self.stream.flush()
        self.shown = True

    def close(self) -> None:
        if self.on and self.shown and self.tty:
            self.stream.write("\n")


@dataclass
class Stepping:
    """Where one call of :meth:`warp_sph.run.loop.RunLoop.run` stands (host values read between chunks)."""

    t_end: float
    t_end_dev: float  # t_end as the device stores it
    t_start: float
    counter0: int
    max_steps: int
    progress: Progress
    last_t: float  # the time of the last good chunk
    t_loop: float
    tnow: float = 0.0
    dtnow: float = 0.0
    counter: int = 0
    ck_mark: int = 0
    chunk_done: bool = True
    status: str = "ok"
    failure: dict | None = None


@contextlib.contextmanager
def sigint_requests_stop(loop):
    """Ctrl-C sets ``loop.stop_requested`` (the loop stops after the piece of steps it is in); a second Ctrl-C
    interrupts at once. Outside the main thread, or where SIGINT has a handler of its own, nothing changes."""
    if threading.current_thread() is not threading.main_thread() or \
            signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        yield
        return

    def handler(signum, frame):
        if loop.stop_requested:
            raise KeyboardInterrupt
        loop.stop_requested = True

    signal.signal(signal.SIGINT, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)
