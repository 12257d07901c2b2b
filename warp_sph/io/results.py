"""What a run produced: :class:`RunResult` (fields, diagnostics, errors, timings, status)."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import numpy as np


@dataclass
class RunResult:
    """Everything a run produced: final fields, diagnostics, named errors, timings and status."""

    case: str
    scheme: str
    operators: dict
    params: dict
    status: str = "ok"  # "ok", "suspect" (finished, but an accuracy monitor broke: see suspect) or "failed"
    failure: dict | None = None  # step, time, particle, field, value, reason
    steps: int = 0
    time: float = 0.0
    particles: int = 0
    wall_time_s: float = 0.0  # the whole call: set-up, compile, run, output
    compile_time_s: float = 0.0
    run_time_s: float = 0.0  # the timed part: the steps (time-stepped schemes) or the evaluation
    particle_steps_per_s: float = 0.0
    fields: dict = field(default_factory=dict)
    diagnostics: dict = field(default_factory=dict)
    errors: dict = field(default_factory=dict)  # errors against the case's reference (lower is better)
    measures: dict = field(default_factory=dict)  # reported quantities that are not errors
    summary: dict = field(default_factory=dict)  # terms compiled in, options recorded
    #: the unit system ("SI", "nondimensional", "unstated"), the case's reference scales in words and the
    #: dimension of each field and diagnostic (warp_sph/io/units.py)
    units: dict = field(default_factory=dict)
    #: the accuracy monitors' breaks (warp_sph/run/monitors.py): per monitor its first, with monitor, field,
    #: value, bound, reason, step, time and particle; a finished run with any is ``suspect``
    suspect: list = field(default_factory=list)

    @property
    def finished(self) -> bool:
        """The run reached its end (``ok`` or ``suspect``): its last state is the end state, not a fallback."""
        return self.status in ("ok", "suspect")

    def to_dict(self, with_fields: bool = False) -> dict:
        """The result as plain JSON-ready data (what ``--json`` prints): numpy values as lists and numbers, NaN
        and infinities as None; the final fields only with `with_fields`."""

        def clean(v):
            if isinstance(v, dict):
                return {k: clean(x) for k, x in v.items()}
            if isinstance(v, (list, tuple)):
                return [clean(x) for x in v]
            if isinstance(v, np.ndarray):
                return clean(v.tolist())
            if isinstance(v, (bool, np.bool_)):
                return bool(v)
            if isinstance(v, (np.floating, float)):
                return float(v) if math.isfinite(v) else None  # strict JSON: NaN and infinities are null
            if isinstance(v, np.integer):
                return int(v)
            return v

        d = {k: getattr(self, k) for k in ("case", "scheme", "operators", "params", "status", "failure", "steps",
                                           "time", "particles", "wall_time_s", "compile_time_s", "run_time_s",
                                           "particle_steps_per_s", "errors", "measures", "summary", "units",
                                           "suspect")}
        if with_fields:
            d["fields"] = self.fields
            d["diagnostics"] = self.diagnostics
        return clean(d)

    def to_json(self, **kw) -> str:
        """Strict JSON (NaN and infinities as null)."""
        return json.dumps(self.to_dict(**kw), indent=1, allow_nan=False)
