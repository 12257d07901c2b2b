"""The run loop's checkpoints: writing one (the state, the clock, the diagnostics rows, where the loop stands) and
restoring a run from one (a restart), as a part of :class:`warp_sph.run.loop.RunLoop`."""

from __future__ import annotations

import os

import numpy as np

from ..base.errors import InputError
from ..io.checkpoint import OPTIONAL_FILL, OPTIONAL_STATE, read_checkpoint, write_checkpoint


class Checkpoints:
    """The checkpoint half of the run loop (it reads the loop's params, solver, clock, diag and loop)."""

    def _restore(self) -> bool:
        p = self.params
        if not p["restart"]:
            return False
        ck = read_checkpoint(p["restart"])
        for k, a in self.solver.state.items():
            if k not in ck["state"]:
                if k in OPTIONAL_STATE:
                    if k in OPTIONAL_FILL:
                        a.fill_(OPTIONAL_FILL[k])
                    continue
                raise InputError(f"checkpoint {p['restart']!r} has no {k!r} array: it was written by another "
                                 f"version of this scheme; rerun from the start")
            if ck["state"][k].shape[0] != a.shape[0]:
                raise InputError(f"checkpoint {p['restart']!r} holds {ck['state'][k].shape[0]} particles, this "
                                 f"set-up {a.shape[0]}: the case parameters changed")
            a.assign(np.asarray(ck["state"][k]).astype(a.numpy().dtype))
        self.clock.clock.assign(np.asarray(ck["clock"]).astype(self.clock.clock.numpy().dtype))
        self.clock.counter.assign(np.array([ck["counter"]], dtype=np.int32))
        self.diag = {k: list(v) for k, v in ck["diagnostics"].items()}
        if self.diag and "step" not in self.diag:  # a checkpoint written before rows recorded their step
            self.diag["step"] = [-1] * self._nrows()
        t = float(ck["clock"][0])
        self.loop.update(rows=self._nrows(), chunk_t0=t)
        if ck["loop"]:
            self.loop.update(ck["loop"])
        if float(p["output_interval"]) > 0:
            self.loop["k_out"] = self.outputs.next_on_restart(t, ck["loop"].get("k_out") if ck["loop"] else None)
        self._ck_source = ck
        host_t = self.loop["host_time"]
        self.solver.after_restore(float(t if host_t is None else host_t))
        return True

    def checkpoint(self) -> None:
        n = self.loop["rows"]
        diag = {k: v[:n] for k, v in self.diag.items()}  # the rows at chunk ends (a restart adds the rest)
        write_checkpoint(self.params["checkpoint"], self.case, self.scheme, dict(self.ops), dict(self.params),
                                {k: a.numpy() for k, a in self.solver.state.items()}, self.clock.clock.numpy(),
                                int(self.clock.counter.numpy()[0]), diag, loop=self.loop, run_id=self.run_id,
                                output=os.path.abspath(self.params["output"]) if self.params["output"] else "",
                                device=self.device)

