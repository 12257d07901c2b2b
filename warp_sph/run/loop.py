"""The time loop every scheme shares: chunks of device steps between host checks, failure detection,
diagnostics, snapshots at the output times, checkpoints, restart, Ctrl-C and progress.

The loop drives a :class:`~warp_sph.solver.Solver` and synchronises with the host only between chunks. Within a
chunk nothing is copied back: dt is chosen on the device, clipped at the next output time or t_end (the clock's
``t_stop``), and the solver's health kernel records the first failing step per particle.

What makes a restart bit-identical: the sequence of device steps and of host actions between them (a cell sort
before a chunk, a new gravity-ramp value after one, the clock's stop time) is a function of the run's state and
of where the loop stands, and a checkpoint stores both. A chunk is planned at its start (``diag_every`` steps, or
fewer where t_stop is near); host actions happen only at whole-chunk boundaries; a run that stops inside a chunk
(``max_steps``, Ctrl-C) records how much of the plan is left, and its restart finishes that plan first. The
output times are the global grid k * output_interval, whether or not a file is written, so that writing output
never changes the numbers, and a restart keeps the same grid.
"""

from __future__ import annotations

import math
import os
import time
import uuid

import numpy as np
import warp as wp

from ..base.config import numpy_dtype
from ..base.errors import RunInterrupted
from ..base.failures import first_failure_kernel
from ..base.launch import StepPlan
from ..io.results import RunResult
from ..io.runfile import RunWriter, output_dtype
from ..io.units import record as units_record
from .monitors import record_breaks
from .outputs import OutputGrid, earlier_snapshots, warn_output_volume
from .progress import LoopResult, Progress, Stepping, log, sigint_requests_stop, wall_fields
from .restore import Checkpoints


class RunLoop(Checkpoints):
    """Runs a solver to t_end (or max_steps) in chunks of diag_every steps, replaying each chunk as a recorded
    :class:`~warp_sph.launch.StepPlan` (one CUDA graph; CPU graphs with threaded gathers) unless WARP_SPH_GRAPH=0."""

    def __init__(self, solver, params: dict, restart: dict | None = None):
        self.solver, self.params = solver, params
        self.case, self.scheme = solver.case.name, solver.scheme_name
        self.ops = solver.operators
        self.clock = solver.clock
        self.device = solver.device
        self.restart = restart
        self.diag: dict = {}
        self.capture = bool(solver.capture) and os.environ.get("WARP_SPH_GRAPH", "1") != "0"
        self._plan = None
        self._plan_key = None
        self._good = None  # device copies of the state after the last good piece
        self._dev = numpy_dtype(self.clock.dtype)  # the device's float type: times compared as it stores them
        # where the loop stands (checkpointed): steps left in the planned chunk, its size, its start time, the
        # next output index, the time of the last host action, and the diagnostics rows at chunk ends
        self.loop = {"plan_left": 0, "plan_total": 0, "chunk_t0": 0.0, "k_out": 1, "host_time": None, "rows": 0,
                     "suspect": []}
        self.run_id = uuid.uuid4().hex
        self.steps_run = 0
        self.stop_requested = False
        self.writer = None
        self.units = units_record(getattr(solver.case, "units", ""), solver.dimensions())
        fields = [f.strip() for f in str(params.get("output_fields") or "").split(",") if f.strip()]
        self._fields = set(fields) | {"x"} if fields else None
        if params.get("output"):
            meta = {"case": self.case, "scheme": self.scheme, "operators": dict(self.ops), "params": dict(params),
                    "units": self.units}
            self.writer = RunWriter(params["output"], meta, output_dtype(params),
                                           params.get("output_format") or "xdmf", run_id=self.run_id)
        self.outputs = OutputGrid(params, self._dev)
        # the scheme's accuracy monitors (run/monitors.py), checked on every diagnostics row
        self.monitors = list(solver.monitors()) if params.get("monitors", "on") == "on" else []
        warn_output_volume(params, self.clock, self.solver, bool(self.restart))

    # ------------------------------------------------------------------------------------------ chunks

    def _chunk(self, nstep: int, full: int) -> None:
        s = self.solver
        if not self.capture or nstep != full:
            for _ in range(nstep):
                s.step()
            return
        key = (nstep, self.clock.t_stop, s.capture_key())
        if self._plan is None or self._plan_key != key:
            def steps():
                for _ in range(nstep):
                    s.step()

            try:
                self._plan, self._plan_key = StepPlan(self.device).record(steps), key
            except Exception as exc:  # a device whose capture fails runs eagerly (nothing ran while recording)
                log.warning("graph capture failed on %s (%s): eager launches instead", self.device, exc)
                self.capture = False
                steps()
                return
        self._plan.replay()

    def _keep_good(self) -> None:
        """Copy the state on the device (no host transfer): what a failure or Ctrl-C falls back to."""
        st = self.solver.state
        if self._good is None:
            self._good = {k: wp.empty_like(a) for k, a in st.items()}
            self._good_clock = wp.empty_like(self.clock.clock)
            self._good_counter = wp.empty_like(self.clock.counter)
        for k, a in st.items():
            wp.copy(self._good[k], a)
        wp.copy(self._good_clock, self.clock.clock)
        wp.copy(self._good_counter, self.clock.counter)
        self._good_loop = dict(self.loop)
        self._good_rows = self._nrows()

    def _back_to_good(self) -> None:
        for k, a in self.solver.state.items():
            wp.copy(a, self._good[k])
        wp.copy(self.clock.clock, self._good_clock)
        wp.copy(self.clock.counter, self._good_counter)

    def _record(self) -> list:
        """One diagnostics row: the solver's record and the step it was taken at; returns the accuracy monitors'
        new breaks on it (each monitor's first is kept in loop["suspect"] with step, time and particle)."""
        row = {**self.solver.record(), "step": int(self.clock.counter.numpy()[0])}
        for k, v in row.items():
            self.diag.setdefault(k, []).append(v)
        if not self.monitors:
            return []
        new = record_breaks(self.monitors, self.diag, self.loop.setdefault("suspect", []), self.solver.particle_id,
                            float(self.clock.clock.numpy()[0]))
        for b in new:
            log.warning("%s: suspect at step %d, t = %.6g: %s", self.case, b["step"], b["time"], b["reason"])
        return new

    def _nrows(self) -> int:
        return len(next(iter(self.diag.values()))) if self.diag else 0

    def _truncate_rows(self, n: int) -> None:
        for k in self.diag:
            del self.diag[k][n:]

    # ------------------------------------------------------------------------------------- output times

    def _out_time(self, k: int) -> float:
        return self.outputs.time(k)

    def _first_output_after(self, t: float) -> int:
        return self.outputs.first_after(t)

    def _set_stop(self) -> None:
        t_end = float(self.params["t_end"])
        interval = float(self.params["output_interval"])
        self.clock.t_stop = min(t_end, self._out_time(self.loop["k_out"])) if interval > 0 else t_end

    def _snapshot_fields(self) -> dict:
        f = self.solver.snapshot_fields()
        return f if self._fields is None else {k: v for k, v in f.items() if k in self._fields}

    def _failure(self, last_t: float) -> dict | None:
        f = self.solver.failures.first(self.params)
        if f is None:
            return None
        slot = f.pop("slot")
        return {"step": f["step"], "time": f["time"], "particle": self.solver.particle_id(slot), "field": f["field"],
                "value": f["value"], "reason": f["reason"], "last_good_time": last_t}

    # ----------------------------------------------------------------------------------------- run

    def run(self) -> LoopResult:
        """Steps to t_end (or max_steps) chunk by chunk; returns the last good fields and how the run ended."""
        r = self._begin()
        with sigint_requests_stop(self):
            try:
                while self.running(r):
                    if self._advance(r):
                        break
            except KeyboardInterrupt:
                r.progress.close()
                self._interrupted()
        return self._end(r)

    def _begin(self) -> Stepping:
        """Restore (a restart) or record the first row, set the output grid, the stop time and the run file."""
        p, clock, L = self.params, self.clock, self.loop
        t_end = float(p["t_end"])
        wp.load_module(first_failure_kernel().module, device=self.device)  # compiled before the loop's clock
        restarted = self._restore()
        if not restarted:
            self._record()
            L["rows"] = self._nrows()
        interval = float(p["output_interval"])
        t_start = float(clock.clock.numpy()[0])
        counter0 = int(clock.counter.numpy()[0])
        if interval > 0 and not restarted:
            L["k_out"] = self._first_output_after(t_start)
        self._set_stop()
        if self.writer is not None and interval > 0:
            earlier = earlier_snapshots(getattr(self, "_ck_source", None)) if restarted else None
            self.writer.begin(*(earlier or (None, None)))
            if not restarted:
                self.writer.snapshot(t_start, counter0, self._snapshot_fields())
        self._keep_good()
        r = Stepping(t_end=t_end, t_end_dev=float(self._dev(t_end)), t_start=t_start, counter0=counter0,
                      max_steps=int(p["max_steps"]) if p["max_steps"] else 0, progress=Progress(p.get("progress")),
                      last_t=t_start, t_loop=time.perf_counter())
        r.tnow, _, r.dtnow, r.counter = clock.read()
        r.ck_mark = r.counter
        return r

    @staticmethod
    def running(r: Stepping) -> bool:
        """Steps are left: before t_end and within max_steps."""
        return r.tnow < r.t_end_dev and not (r.max_steps and r.counter - r.counter0 >= r.max_steps)

    def _advance(self, r: Stepping) -> bool:
        """One piece of steps (a whole chunk, or what is left of one): plan, run, check. True: the run failed."""
        return self._check(r, self._launch(r))

    def _launch(self, r: Stepping) -> int:
        """Plan the piece and launch it (device work only: a replay returns before the steps are done)."""
        p, s, clock, L = self.params, self.solver, self.clock, self.loop
        chunk = max(1, int(p["diag_every"]))
        if L["plan_left"] == 0:  # a new chunk: planned now, from the state only
            n = chunk
            if r.dtnow > 0:  # near t_stop, no chunk of steps that would only idle at dt = 0
                n = max(1, min(n, int(math.ceil((clock.t_stop - r.tnow) / r.dtnow)) + 1))
            L.update(plan_left=n, plan_total=n, chunk_t0=r.tnow)
            s.before_chunk(r.counter)
        n = L["plan_left"]
        if r.max_steps:
            n = min(n, r.max_steps - (r.counter - r.counter0))
        self._chunk(n, chunk if n == L["plan_total"] else -1)
        return n

    def _check(self, r: Stepping, n: int) -> bool:
        """After a piece of n steps: read the clock, the failures and (at a chunk's end) the diagnostics and
        monitors, keep the good state. True: the run failed."""
        p, s, clock, L = self.params, self.solver, self.clock, self.loop
        L["plan_left"] -= n
        r.tnow, _, r.dtnow, r.counter = clock.read()
        failure = self._failure(r.last_t)
        if failure is None and r.tnow < r.t_end_dev and r.dtnow < float(p["dt_min"]):
            failure = {"step": r.counter, "time": r.tnow, "particle": s.particle_id(int(s.dt_particle())),
                       "field": "dt", "value": r.dtnow, "reason": "time step collapsed", "last_good_time": r.last_t}
        r.chunk_done = L["plan_left"] == 0
        if failure is None and r.chunk_done:
            failure = self._end_of_chunk(r.tnow, r.counter, r.dtnow, r.t_end_dev,
                                         float(p.get("max_energy_growth") or 0.0), r.last_t)
        if failure is not None:
            r.status, r.failure = "failed", failure
            return True
        self._keep_good()
        r.last_t = r.tnow
        if self.stop_requested:
            raise KeyboardInterrupt
        ck_every = int(p["checkpoint_every"])
        if r.chunk_done and p["checkpoint"] and ck_every and r.counter // ck_every > r.ck_mark // ck_every:
            self.checkpoint()
        if r.chunk_done:
            r.ck_mark = r.counter
        frac = (r.tnow - r.t_start) / (r.t_end - r.t_start) if r.t_end > r.t_start else 1.0
        if r.max_steps:
            frac = max(frac, (r.counter - r.counter0) / r.max_steps)
        r.progress.update(f"{self.case}: t = {r.tnow:.5g} / {r.t_end:.5g} ({100 * r.tnow / r.t_end:.1f} % of "
                          f"t_end), step {r.counter}, dt = {r.dtnow:.3g}", frac)
        return False

    def _end(self, r: Stepping) -> LoopResult:
        """The run's result: on a failure the state of the last good chunk, else a last row where the run stopped
        inside a chunk."""
        s, clock, failure = self.solver, self.clock, r.failure
        if r.progress.shown:
            r.progress.update(f"{self.case}: t = {r.tnow:.5g} / {r.t_end:.5g} ({100 * r.tnow / r.t_end:.1f} % of "
                              f"t_end), step {r.counter}, {r.status}", 1.0 if r.status != "failed" else 0.0,
                              force=True)
        r.progress.close()
        loop_time = time.perf_counter() - r.t_loop
        steps = int(clock.counter.numpy()[0]) if failure is None else failure["step"]
        t_final = failure["time"] if failure else float(clock.clock.numpy()[0])
        if failure is not None:  # the fields returned are those of the last good chunk
            self._back_to_good()
            self.loop = dict(self._good_loop)
            host_t = self.loop["host_time"]
            s.after_restore(r.last_t if host_t is None else host_t)
        elif not r.chunk_done or self._nrows() == 0:  # stopped inside a chunk: a last row for this result
            self._record()
        if r.status == "ok" and self.loop.get("suspect"):  # finished, but a monitor broke: not an ok run
            r.status = "suspect"
        self.steps_run = max(0, steps - r.counter0)
        return LoopResult(r.status, failure, s.fields(), t_final, steps, loop_time, self.steps_run)

    def _end_of_chunk(self, tnow, counter, dtnow, t_end_dev, growth, last_t) -> dict | None:
        """At a whole-chunk boundary: diagnostics, the energy and stalled-clock checks, host actions, output."""
        L, s = self.loop, self.solver
        new = self._record()
        if new and self.params.get("strict"):  # strict: the first break is a failure
            b = new[0]
            return {"step": counter, "time": tnow, "particle": b["particle"], "field": b["field"],
                    "value": b["value"], "reason": f"suspect ({b['reason']}; strict)", "last_good_time": last_t}
        ke = self.diag.get("kinetic_energy")
        if growth > 0 and ke and len(ke) > 1 and ke[-1] > growth * max(max(ke[:-1]), 1e-300):
            return {"step": counter, "time": tnow, "particle": -1, "field": "kinetic_energy", "value": float(ke[-1]),
                    "reason": "energy growth", "last_good_time": last_t}
        if tnow <= L["chunk_t0"] and tnow < t_end_dev:
            return {"step": counter, "time": tnow, "particle": s.particle_id(int(s.dt_particle())), "field": "time",
                    "value": dtnow, "reason": f"time stopped advancing (t = {tnow:.17g} after a whole chunk of "
                    f"steps: dt = {dtnow:.3g} is below the resolution of t in {self.clock.dtype})",
                    "last_good_time": last_t}
        s.after_chunk(tnow)
        L["host_time"] = tnow
        L["rows"] = self._nrows()
        if float(self.params["output_interval"]) > 0 and tnow >= float(self._dev(self._out_time(L["k_out"]))):
            if self.writer is not None:
                self.writer.snapshot(tnow, counter, self._snapshot_fields())
            L["k_out"] = self._first_output_after(tnow)
            self._set_stop()
        return None

    def _interrupted(self) -> None:
        """Ctrl-C: back to the last completed piece, a final checkpoint where checkpointing is on, then
        RunInterrupted (a KeyboardInterrupt) with where to resume from."""
        self._back_to_good()
        self.loop = dict(self._good_loop)
        self._truncate_rows(self._good_rows)
        host_t = self.loop["host_time"]
        t = float(self._good_clock.numpy()[0])
        self.solver.after_restore(t if host_t is None else host_t)
        ck = ""
        if self.params["checkpoint"]:
            self.checkpoint()
            ck = self.params["checkpoint"]
        partial = self.writer.work if self.writer is not None and self.writer.started else ""
        raise RunInterrupted(t, int(self._good_counter.numpy()[0]), ck, partial) from None

    def execute(self, t_wall0: float) -> RunResult:
        """Run the loop and return the RunResult (fields: the last good state; errors are the case's to add)."""
        return self.result(self.run(), t_wall0)

    def result(self, out: LoopResult, t_wall0: float) -> RunResult:
        """The RunResult of a finished loop (`out`: what run() or _end() returned)."""
        wp.synchronize_device(self.device)
        s = self.solver
        res = RunResult(case=self.case, scheme=self.scheme, operators=dict(self.ops), params=dict(self.params),
                        status=out.status, failure=out.failure, steps=out.steps, time=out.time, particles=s.particles,
                        wall_time_s=time.perf_counter() - t_wall0, compile_time_s=s.compile_time,
                        run_time_s=out.loop_time_s,
                        particle_steps_per_s=s.particles * out.steps_run / out.loop_time_s if out.loop_time_s > 0
                        else 0.0,
                        fields=out.fields, diagnostics={k: np.asarray(v) for k, v in self.diag.items()},
                        units=self.units, suspect=[dict(b) for b in self.loop.get("suspect", [])])
        res.params["device"] = self.device
        return res

    def finish(self, res: RunResult) -> None:
        """Checkpoint and output files for a finished RunResult."""
        p = self.params
        if p["checkpoint"] and res.finished:
            self.checkpoint()
        if self.writer is not None:
            interval = float(p["output_interval"])
            reached_end = res.time >= float(self._dev(float(p["t_end"])))
            if interval > 0 and res.finished and reached_end and self.writer.last_time < res.time:
                self.writer.snapshot(res.time, res.steps, self._snapshot_fields())
            res.summary["snapshots"] = self.writer.count
            res.summary["output"] = p["output"]
            self.writer.finish(res, wall_fields(self.solver))
