"""The time loop every scheme shares: chunks of device steps between host checks, failure detection,
diagnostics, snapshots at exact output times, checkpoints, restart and progress.

A scheme hands over its step function and device arrays; the loop synchronises with the host only every
``diag_every`` steps. Between checks nothing is copied back: dt is chosen on the device, clipped at the next
output time or t_end (``t_stop``), and a per-particle health kernel records the first failing step.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import warp as wp

from . import io as run_io
from .errors import InputError
from .factory import StepPlan
from .timestep import blocks, first_failure_kernel


@dataclass
class LoopResult:
    status: str
    failure: dict | None
    fields: dict  # the last good fields
    time: float
    steps: int
    loop_time_s: float
    snapshots: list = field(default_factory=list)


class RunLoop:
    """step(): advance one step on the device; record(): append diagnostics; fields(): the fields now (full);
    snapshot_fields(): what an output snapshot keeps; state: the device arrays a checkpoint holds; health:
    (fail_step, fail_code, fail_time, fail_value) device arrays; failure_fields: code -> (field, reason);
    dt_particle(): the slot limiting dt (for a dt collapse); after_restore / after_chunk / before_chunk(counter):
    hooks; particle_id(slot): the set-up's number of the particle stored in a slot (schemes that sort)."""

    def __init__(self, case: str, scheme: str, ops: dict, params: dict, np_dtype, clock, counter, t_stop: list,
                 state: dict, health: tuple, failure_fields: dict, step: Callable, record: Callable,
                 fields: Callable, snapshot_fields: Callable | None = None, diag: dict | None = None,
                 dt_particle: Callable | None = None, after_restore: Callable | None = None,
                 after_chunk: Callable | None = None, capture: bool = False, capture_key: Callable | None = None,
                 device: str = "cpu", before_chunk: Callable | None = None, particle_id: Callable | None = None):
        self.case, self.scheme, self.ops, self.params = case, scheme, ops, params
        self.npt = np_dtype
        self.clock, self.counter, self.t_stop = clock, counter, t_stop
        self.state, self.health, self.failure_fields = state, health, failure_fields
        self.step, self.record, self.fields = step, record, fields
        self.snapshot_fields = snapshot_fields or fields
        self.diag = diag if diag is not None else {}
        self.dt_particle = dt_particle or (lambda: -1)
        self.after_restore = after_restore or (lambda t: None)
        self.after_chunk = after_chunk or (lambda t: None)
        self.before_chunk = before_chunk or (lambda counter: None)  # device work only (e.g. a sort by cell)
        self.particle_id = particle_id or (lambda k: k)  # storage slot -> the set-up's particle number
        # replay whole chunks as a recorded StepPlan (CPU graphs + threaded gathers; one CUDA graph): the step
        # must launch only kernels (no host work) and take its changing scalars from device arrays; t_stop is
        # baked, so a new value re-records. WARP_SPH_GRAPH=0 turns it off (eager launches, e.g. to profile).
        import os

        self.capture = bool(capture) and os.environ.get("WARP_SPH_GRAPH", "1") != "0"
        self.device = device
        self.capture_key = capture_key or (lambda: None)  # other baked values (e.g. a ramped gravity)
        self._plan = None
        self._plan_key = None
        self._first = None
        self._good = None  # device copies of the state after the last good chunk

    def _chunk(self, nstep: int, full: int) -> None:
        if not self.capture or nstep != full:
            for _ in range(nstep):
                self.step()
            return
        key = (nstep, self.t_stop[0], self.capture_key())
        if self._plan is None or self._plan_key != key:
            def steps():
                for _ in range(nstep):
                    self.step()

            try:
                self._plan, self._plan_key = StepPlan(self.device).record(steps), key
            except Exception as exc:  # a device whose capture fails runs eagerly (nothing ran while recording)
                import logging

                logging.getLogger("warp_sph").warning("graph capture failed on %s (%s): eager launches instead",
                                                      self.device, exc)
                self.capture = False
                steps()
                return
        self._plan.replay()

    def _keep_good(self) -> None:
        """Copy the state on the device (no host transfer): what a failure falls back to."""
        if self._good is None:
            self._good = {k: wp.empty_like(a) for k, a in self.state.items()}
            self._good_clock = wp.empty_like(self.clock)
            self._good_counter = wp.empty_like(self.counter)
        for k, a in self.state.items():
            wp.copy(self._good[k], a)
        wp.copy(self._good_clock, self.clock)
        wp.copy(self._good_counter, self.counter)

    def _back_to_good(self) -> None:
        for k, a in self.state.items():
            wp.copy(a, self._good[k])
        wp.copy(self.clock, self._good_clock)
        wp.copy(self.counter, self._good_counter)

    def _restore(self) -> bool:
        p = self.params
        if not p["restart"]:
            return False
        ck = run_io.read_checkpoint(p["restart"])
        for k, a in self.state.items():
            if k not in ck["state"]:
                if k == "order":
                    continue  # written before the slot order was kept: the set-up's order stands
                raise InputError(f"checkpoint {p['restart']!r} has no {k!r} array: it was written by another "
                                 f"version of this scheme; rerun from the start")
            if ck["state"][k].shape[0] != a.shape[0]:
                raise InputError(f"checkpoint {p['restart']!r} holds {ck['state'][k].shape[0]} particles, this "
                                 f"set-up {a.shape[0]}: the case parameters changed")
            a.assign(np.asarray(ck["state"][k]).astype(a.numpy().dtype))
        self.clock.assign(np.asarray(ck["clock"]).astype(self.npt))
        self.counter.assign(np.array([ck["counter"]], dtype=np.int32))
        for k in self.diag:
            self.diag[k] = list(ck["diagnostics"].get(k, []))
        self.after_restore(float(ck["clock"][0]))
        return True

    def checkpoint(self) -> None:
        run_io.write_checkpoint(self.params["checkpoint"], self.case, self.scheme, dict(self.ops), dict(self.params),
                                {k: a.numpy() for k, a in self.state.items()}, self.clock.numpy(),
                                int(self.counter.numpy()[0]), self.diag)

    def _failure(self, last_t: float) -> dict | None:
        fail_step, fail_code, fail_time, fail_value = self.health
        n = fail_step.shape[0]
        if self._first is None:
            self._first = wp.zeros(blocks(n), dtype=wp.int32, device=self.device)
        wp.launch(first_failure_kernel(), dim=self._first.shape[0], inputs=[fail_step, n, self._first],
                  device=self.device)
        if int(self._first.numpy().min()) == np.iinfo(np.int32).max:
            return None  # the whole record is read only when a particle failed
        seen = fail_step.numpy()
        k = int(np.argmin(np.where(seen > 0, seen, np.iinfo(np.int32).max)))
        fld, why = self.failure_fields[int(fail_code.numpy()[k])]
        return {"step": int(seen[k]), "time": float(fail_time.numpy()[k]), "particle": self.particle_id(k),
                "field": fld,
                "value": float(fail_value.numpy()[k]), "reason": why, "last_good_time": last_t}

    def run(self) -> LoopResult:
        p = self.params
        t_end = float(p["t_end"])
        t_end_dev = float(self.npt(t_end))  # t_end as the device stores it (float32 runs stop on the rounded value)
        wp.load_module(first_failure_kernel().module, device=self.device)  # compiled before the loop's clock
        restarted = self._restore()
        if not restarted:
            self.record()
        interval = float(p["output_interval"])
        t_start = float(self.clock.numpy()[0])
        next_out = t_start + interval if interval > 0 else float("inf")
        self.t_stop[0] = min(t_end, next_out)  # steps land exactly on the output times
        snapshots = []
        if p["output"] and interval > 0 and not restarted:
            snapshots.append((t_start, int(self.counter.numpy()[0]), self.snapshot_fields()))
        chunk = max(1, int(p["diag_every"]))
        max_steps = int(p["max_steps"]) if p["max_steps"] else 0
        ck_every = int(p["checkpoint_every"])
        show = bool(p["progress"]) and sys.stderr.isatty()
        last_show = time.perf_counter()
        status, failure = "ok", None
        self._keep_good()
        last_t = t_start
        steps_done = 0
        t_loop = time.perf_counter()
        counter = int(self.counter.numpy()[0])
        tnow, dtnow = t_start, float(self.clock.numpy()[2])
        while True:
            nstep = chunk if not max_steps else min(chunk, max_steps - steps_done)
            if dtnow > 0:  # near t_stop, no chunk of steps that would only idle at dt = 0 (dt grows <= 1.1x a step)
                nstep = max(1, min(nstep, int(math.ceil((self.t_stop[0] - tnow) / dtnow)) + 1))
            self.before_chunk(counter)
            self._chunk(nstep, chunk)
            steps_done += nstep
            tnow, _, dtnow = (float(v) for v in self.clock.numpy())
            counter = int(self.counter.numpy()[0])
            failure = self._failure(last_t)
            if failure is None and tnow < t_end_dev and dtnow < float(p["dt_min"]):
                failure = {"step": int(self.counter.numpy()[0]), "time": tnow,
                           "particle": self.particle_id(int(self.dt_particle())),
                           "field": "dt", "value": dtnow, "reason": "time step collapsed", "last_good_time": last_t}
            if failure is not None:
                status = "failed"
                break
            self.record()
            growth = float(p.get("max_energy_growth") or 0.0)
            ke = self.diag.get("kinetic_energy")
            if growth > 0 and ke and len(ke) > 1 and ke[-1] > growth * max(max(ke[:-1]), 1e-300):
                failure = {"step": int(self.counter.numpy()[0]), "time": tnow, "particle": -1,
                           "field": "kinetic_energy", "value": float(ke[-1]), "reason": "energy growth",
                           "last_good_time": last_t}
                status = "failed"
                break
            self._keep_good()
            last_t = tnow
            self.after_chunk(tnow)
            if p["output"] and tnow >= next_out * (1 - 1e-12):
                snapshots.append((tnow, int(self.counter.numpy()[0]), self.snapshot_fields()))
                while next_out <= tnow * (1 + 1e-12):
                    next_out += interval
                self.t_stop[0] = min(t_end, next_out)
            if p["checkpoint"] and ck_every and steps_done % ck_every < nstep:
                self.checkpoint()
            if show and time.perf_counter() - last_show > 0.5:
                last_show = time.perf_counter()
                sys.stderr.write(f"\r{self.case}: t = {tnow:.5g} / {t_end:.5g}, {int(self.counter.numpy()[0])} steps, "
                                 f"dt = {dtnow:.3g}   ")
            if tnow >= t_end_dev or (max_steps and steps_done >= max_steps):
                break
        if show:
            sys.stderr.write("\n")
        loop_time = time.perf_counter() - t_loop
        steps = int(self.counter.numpy()[0]) if failure is None else failure["step"]
        t_final = failure["time"] if failure else float(self.clock.numpy()[0])
        if failure is not None:  # the fields returned are those of the last good chunk
            self._back_to_good()
            self.after_restore(last_t)
        last = self.fields()
        return LoopResult(status, failure, last, t_final, steps, loop_time, snapshots)

    def finish(self, res) -> None:
        """Checkpoint and output files for a finished RunResult."""
        p = self.params
        if p["checkpoint"] and res.status == "ok":
            self.checkpoint()
        if p["output"]:
            snaps = self._snapshots
            interval = float(p["output_interval"])
            if interval > 0 and res.status == "ok" and (not snaps or snaps[-1][0] < res.time):
                snaps.append((res.time, res.steps, self.snapshot_fields()))
            res.summary["snapshots"] = len(snaps)
            run_io.write_result(res, p["output"], snaps)
            res.summary["output"] = p["output"]

    def execute(self, particles: int, t_wall0: float, compile_time: float, device: str):
        """Run the loop and return the RunResult (fields: the last good state; errors are the case's to add)."""
        from .simulation import RunResult

        out = self.run()
        self._snapshots = out.snapshots
        wp.synchronize_device(device)
        res = RunResult(case=self.case, scheme=self.scheme, operators=dict(self.ops), params=dict(self.params),
                        status=out.status, failure=out.failure, steps=out.steps, time=out.time, particles=particles,
                        wall_time_s=time.perf_counter() - t_wall0, compile_time_s=compile_time,
                        particle_steps_per_s=particles * out.steps / out.loop_time_s if out.loop_time_s > 0 else 0.0,
                        fields=out.fields, diagnostics={k: np.asarray(v) for k, v in self.diag.items()})
        res.params["device"] = device
        return res
