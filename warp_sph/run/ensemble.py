"""Several simulations at once on one device (issue #39 item 5): :func:`simulate_together`.

A small run (1e4–1e5 particles) leaves a GPU mostly idle: its steps are short kernels, launch- and latency-bound,
and a process pool sharing the card does not help (the card time-slices the processes' contexts: bench/README.md,
"Ensembles"). Here the runs share one process and one context: each run's chunks are recorded and replayed on a
CUDA stream of its own, and the runs take turns chunk by chunk — every run's chunk is launched, then every run is
checked (clock, failures, diagnostics, monitors) — so the card works on all of them at once. On the CPU the runs
take turns the same way. Each run is the run :func:`~warp_sph.simulate` makes of it: the same kernels in the same
order, so the same numbers bit for bit; only its timings differ (``run_time_s`` spans the ensemble's turns)."""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass

import warp as wp

from ..base.config import resolve_device
from ..base.errors import InputError
from ..io.results import RunResult
from .loop import RunLoop
from .progress import Stepping
from .simulate import cap_smoke_steps, complete_run, make_loop, resolve_run


@dataclass
class _Job:
    case: object
    params: dict
    restart: dict | None
    loop: RunLoop
    stepping: Stepping
    stream: object
    t0: float
    n: int = 0


def _on(stream):
    """The scope of one run's device work: its stream (no wait on the stream before it), or nothing on the CPU."""
    return wp.ScopedStream(stream, sync_enter=False) if stream is not None else contextlib.nullcontext()


def simulate_together(runs, device: str | None = None) -> list[RunResult]:
    """Run several simulations at once on one device; returns their RunResults in the order given.

    runs: dicts of :func:`~warp_sph.simulate`'s arguments (``case``, and optionally ``scheme``, ``operators`` and
    any parameter); device: the device of every run (default: each run's ``device`` parameter, which must be the
    same for all). Every run is checked before any is built (bad input raises InputError naming the run); each
    fails, ends ``suspect`` or writes its files on its own. The results equal those of :func:`~warp_sph.simulate`
    run by run, bit for bit; their ``run_time_s`` and ``particle_steps_per_s`` are those of runs sharing the
    device (compare timings of runs made one by one)."""
    specs = []
    for k, cfg in enumerate(runs):
        cfg = dict(cfg)
        if "case" not in cfg:
            raise InputError(f"run {k} of simulate_together names no case: give dicts with 'case' (and optionally "
                             f"'scheme', 'operators' and parameters)")
        case, scheme, ops = cfg.pop("case"), cfg.pop("scheme", None), cfg.pop("operators", None)
        if device is not None:
            cfg["device"] = device
        cspec, sspec, p, ops, restart = resolve_run(case, scheme, ops, cfg)
        if not sspec.time_stepped:
            raise InputError(f"run {k} ({case!r}): scheme {sspec.name!r} is not time-stepped; run it with "
                             f"simulate() (its one evaluation has nothing to share)")
        cap_smoke_steps(sspec, p)
        specs.append((cspec, sspec, p, ops, restart))
    devices = {str(resolve_device(p["device"])) for _, _, p, _, _ in specs}
    if len(devices) > 1:
        raise InputError(f"simulate_together runs on one device; these runs ask for {sorted(devices)}: pass "
                         f"device=... (or run a study with one worker per GPU)")
    jobs = []
    for k, (cspec, sspec, p, ops, restart) in enumerate(specs):
        dev = wp.get_device(resolve_device(p["device"]))
        stream = wp.Stream(dev) if dev.is_cuda else None
        with _on(stream):
            t0 = time.perf_counter()
            try:
                loop = make_loop(cspec, sspec, p, ops, restart)
            except InputError as exc:  # what only the set-up finds (a box too small for h, ...)
                raise InputError(f"run {k} ({cspec.name!r}): {exc}") from None
            jobs.append(_Job(cspec, p, restart, loop, loop._begin(), stream, t0))
    active = [j for j in jobs if j.loop.running(j.stepping)]
    while active:
        for j in active:  # every run's next piece, launched: the device works on them together
            with _on(j.stream):
                j.n = j.loop._launch(j.stepping)
        still = []
        for j in active:  # then each checked (its reads wait for its own piece)
            with _on(j.stream):
                failed = j.loop._check(j.stepping, j.n)
            if not failed and j.loop.running(j.stepping):
                still.append(j)
        active = still
    out = []
    for j in jobs:
        with _on(j.stream):
            res = j.loop.result(j.loop._end(j.stepping), j.t0)
            out.append(complete_run(j.case, j.loop, res, j.params, j.restart))
    return out
