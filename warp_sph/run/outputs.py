"""The output times of a run: the global grid k * output_interval, as the device stores times, and the warning a
run gets when it asks for more snapshots than a user likely means.

The grid is the same whether or not a file is written (so writing output never changes the numbers) and a restart
keeps it; the clock lands on each output time exactly, which shortens the step before it."""

from __future__ import annotations

import math
import os
import warnings

import numpy as np

from ..io.atomic import partial_path
from ..io.runfile import output_dtype, run_file_id
from .progress import log

#: more snapshots than this in one run is warned about (SNAPSHOT_VALUES: the numbers per particle a snapshot holds,
#: roughly: positions, velocity, density, pressure, mass, h, for the size estimate)
SNAPSHOTS_WARN = 1000
SNAPSHOT_VALUES = 10


class OutputGrid:
    """The output times k * interval of a run's parameters, compared as the device's float type stores them
    (``dev``: numpy's float32 or float64)."""

    def __init__(self, params: dict, dev):
        self.params, self.dev = params, dev

    def time(self, k: int) -> float:
        return k * float(self.params["output_interval"])

    def first_after(self, t: float) -> int:
        """The smallest k with k * interval (as the device stores it) > t (an interval below the resolution of t
        skips to the first grid time the device can tell from t)."""
        interval = float(self.params["output_interval"])
        dev = self.dev
        k = max(1, int(math.floor(t / interval)))
        while k > 1 and float(dev(self.time(k - 1))) > t:
            k -= 1
        for _ in range(8):
            if float(dev(self.time(k))) > t:
                return k
            k += 1
        nxt = float(np.nextafter(dev(t), dev(np.inf)))
        k = max(k, int(math.ceil(nxt / interval)))
        while float(dev(self.time(k))) <= t:
            k = max(k + 1, int(k * 1.5))
        return k

    def next_on_restart(self, t: float, k_saved) -> int:
        """The pending output index of a restart at time t: the checkpoint's, unless its output time is not after t
        by more than the clock can resolve (a run that ended at t_end = k * interval in decimal, k * interval in
        binary lying an ulp beyond it: the next output would be a step of ~1e-17), and then the next grid time."""
        eps = max(float(self.params["dt_min"]), 8.0 * float(np.spacing(abs(t) + 1.0)))
        if k_saved is not None and float(self.dev(self.time(int(k_saved)))) > t + eps:
            return int(k_saved)
        return self.first_after(t + eps)


def warn_output_volume(params: dict, clock, solver, restarted: bool) -> None:
    """A warning where the output interval asks for more snapshots than a user likely means: their number and
    the bytes they take (each output time is hit exactly, so each one also shortens a step)."""
    interval = float(params["output_interval"])
    if interval <= 0:
        return
    t0 = float(clock.clock.numpy()[0]) if restarted else 0.0
    n = int(math.ceil(max(0.0, float(params["t_end"]) - t0) / interval))
    if n <= SNAPSHOTS_WARN:
        return
    itemsize = 4 if output_dtype(params) == "float32" else 8
    nbytes = n * int(solver.particles) * SNAPSHOT_VALUES * itemsize
    warnings.warn(f"output_interval {interval:g} asks for {n} snapshots (about {nbytes / 1e6:.3g} MB of fields "
                  f"for {int(solver.particles)} particles); each output time is hit exactly, which shortens the "
                  f"step before it: raise output_interval for fewer", stacklevel=3)


def earlier_snapshots(ck: dict | None):
    """(file, last step) holding the snapshots that the run a restart continues (its checkpoint `ck`) wrote before
    the checkpoint, or None: its run file or, if it was killed, its working file (matched by run id)."""
    if not ck or not ck.get("output") or not ck.get("run_id"):
        return None
    for path in (partial_path(ck["output"]), ck["output"]):
        if os.path.exists(path) and run_file_id(path) == ck["run_id"]:
            return path, int(ck["counter"])
    log.warning("the snapshots before the restart time (run file %s of the checkpointed run) were not found; "
                "the new run file starts at the restart time", ck["output"])
    return None
