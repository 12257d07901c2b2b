"""Schemes, cases and `simulate`: the scheme base and the run result.

Schemes register through the entry-point group ``warp_sph.schemes`` and cases through
``warp_sph.cases`` (an entry point may give one :class:`CaseSpec` or a list of them), exactly as an
outside package would add its own; the core names no scheme or case. A case is a declaration
(geometry, physics, parameters with defaults, reference solution, named errors); a scheme turns a
case and a choice of operators (by slot) into a run.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from .errors import InputError, unknown_name
from .registry import iter_plugins, operator_info

SCHEME_GROUP = "warp_sph.schemes"
CASE_GROUP = "warp_sph.cases"

#: Parameters every case accepts (issue #3/#4): name -> (default, description)
COMMON_PARAMS = {
    "dx": (None, "initial particle spacing (case default if omitted)"),
    "t_end": (None, "end time in seconds (case default if omitted)"),
    "jitter": (0.0, "initial position noise, as a fraction of dx"),
    "dtype": ("float64", "float32 or float64"),
    "device": (None, "Warp device (cpu, cuda, ...)"),
    "seed": (0, "seed of the random initial noise"),
    "output": ("", "HDF5 run file to write (with an .xdmf beside it for ParaView); empty: none"),
    "output_interval": (0.0, "time between field snapshots in the output (0: final fields only)"),
    "output_fields": ("", "comma-separated fields to snapshot (empty: all)"),
    "checkpoint": ("", "checkpoint file, rewritten atomically every checkpoint_every steps and at the end"),
    "checkpoint_every": (0, "steps between checkpoints (0: only at the end)"),
    "restart": ("", "continue from this checkpoint (case, operators and parameters come from it)"),
    "progress": (False, "print progress to stderr (only on a terminal)"),
    "max_energy_growth": (0.0, "fail when the kinetic energy exceeds this factor times its largest earlier value "
                               "(0: off; for cases without energy input)"),
}


@dataclass(frozen=True)
class CaseSpec:
    """A case: which scheme runs it, its parameters, how to set it up and which errors it reports."""

    name: str
    scheme: str
    summary: str
    params: dict  # case-specific name -> (default, description); common ones are added
    setup: Callable[[dict], Any]  # params -> scheme-specific set-up
    errors: Callable[[Any, dict], dict]  # (result, params) -> {error name: value}
    error_names: tuple = ()
    reference: str = ""

    def all_params(self) -> dict:
        out = dict(COMMON_PARAMS)
        out.update(self.params)
        return out


@dataclass(frozen=True)
class SchemeSpec:
    """A scheme: its operator slots with defaults, its pairing rules and its runner."""

    name: str
    summary: str
    slots: dict  # slot -> (default operator, description)
    check_operators: Callable[[dict, dict], None]  # (operators by slot, params) -> raises InputError
    run: Callable[..., "RunResult"]  # (case, params, operators) -> RunResult
    params: dict = field(default_factory=dict)  # scheme options every case of it accepts
    primary_slot: str = ""  # the slot a bare operator name sets in studies (default: the first slot)

    def primary(self) -> str:
        return self.primary_slot or next(iter(self.slots))


@dataclass
class RunResult:
    """Everything a run produced: final fields, diagnostics, named errors, timings and status."""

    case: str
    scheme: str
    operators: dict
    params: dict
    status: str = "ok"  # "ok" or "failed"
    failure: dict | None = None  # step, time, particle, field, value, reason
    steps: int = 0
    time: float = 0.0
    particles: int = 0
    wall_time_s: float = 0.0
    compile_time_s: float = 0.0
    particle_steps_per_s: float = 0.0
    fields: dict = field(default_factory=dict)
    diagnostics: dict = field(default_factory=dict)
    errors: dict = field(default_factory=dict)
    summary: dict = field(default_factory=dict)  # terms compiled in, options recorded

    def to_dict(self, with_fields: bool = False) -> dict:
        def clean(v):
            if isinstance(v, dict):
                return {k: clean(x) for k, x in v.items()}
            if isinstance(v, (list, tuple)):
                return [clean(x) for x in v]
            if isinstance(v, np.ndarray):
                return clean(v.tolist())
            if isinstance(v, (np.floating, float)):
                return float(v) if math.isfinite(v) else str(float(v))
            if isinstance(v, np.integer):
                return int(v)
            return v

        d = {k: getattr(self, k) for k in ("case", "scheme", "operators", "params", "status", "failure", "steps",
                                           "time", "particles", "wall_time_s", "compile_time_s",
                                           "particle_steps_per_s", "errors", "summary")}
        if with_fields:
            d["fields"] = self.fields
            d["diagnostics"] = self.diagnostics
        return clean(d)

    def to_json(self, **kw) -> str:
        return json.dumps(self.to_dict(**kw), indent=1)


_SCHEMES: dict[str, SchemeSpec] = {}
_CASES: dict[str, CaseSpec] = {}
_loaded = False


def _load() -> None:
    global _loaded
    if _loaded:
        return
    _loaded = True
    for ep, specs in iter_plugins(SCHEME_GROUP, "scheme", SchemeSpec, named=True):
        for spec in specs:
            _SCHEMES.setdefault(spec.name, spec)
    for ep, specs in iter_plugins(CASE_GROUP, "case", CaseSpec):
        for spec in specs:
            _CASES.setdefault(spec.name, spec)


def _add(table: dict, kind: str, spec):
    _load()
    if spec.name in table and table[spec.name] is not spec:
        raise InputError(f"a {kind} named {spec.name!r} is already registered")
    table[spec.name] = spec
    return spec


def _get(table: dict, kind: str, name):
    _load()
    try:
        return table[name]
    except (KeyError, TypeError):
        raise unknown_name(kind, name, table) from None


def register_scheme(spec: SchemeSpec) -> SchemeSpec:
    return _add(_SCHEMES, "scheme", spec)


def register_case(spec: CaseSpec) -> CaseSpec:
    return _add(_CASES, "case", spec)


def scheme_names() -> list[str]:
    _load()
    return sorted(_SCHEMES)


def case_names() -> list[str]:
    _load()
    return sorted(_CASES)


def get_scheme(name: str) -> SchemeSpec:
    return _get(_SCHEMES, "scheme", name)


def get_case(name: str) -> CaseSpec:
    return _get(_CASES, "case", name)


def resolve_params(case: CaseSpec, scheme: SchemeSpec, given: dict) -> dict:
    """Case defaults overlaid with the given values; unknown names are refused with suggestions."""
    table = case.all_params()
    table.update({k: v for k, v in scheme.params.items() if k not in table})
    for k in given:
        if k not in table:
            raise unknown_name(f"parameter of case {case.name!r}", k, table)
    params = {k: v[0] for k, v in table.items()}
    for k, v in given.items():
        default = table[k][0]
        if v is not None and isinstance(default, bool) and not isinstance(v, bool):
            v = str(v).lower() in ("1", "true", "yes", "on")
        elif v is not None and isinstance(default, (int, float)) and not isinstance(default, bool):
            try:
                v = type(default)(v) if not (isinstance(default, int) and isinstance(v, float)) else v
            except (TypeError, ValueError):
                raise InputError(f"parameter {k!r} must be a number, got {v!r}") from None
        if isinstance(v, float) and v != v:
            raise InputError(f"parameter {k!r} is NaN; give a number")
        params[k] = v
    return params


def resolve_operators(scheme: SchemeSpec, operators) -> dict:
    """Slot -> operator name, from the scheme defaults; a bare string sets every slot."""
    ops = {slot: default for slot, (default, _) in scheme.slots.items()}
    if isinstance(operators, str):
        operators = {slot: operators for slot in scheme.slots}
    for slot, name in (operators or {}).items():
        if slot not in scheme.slots:
            raise unknown_name(f"operator slot of scheme {scheme.name!r}", slot, scheme.slots)
        operator_info(name)
        ops[slot] = name
    return ops


def simulate(case: str, scheme: str | None = None, operators=None, **params) -> RunResult:
    """Run a case with a scheme (the case's own by default) and operators chosen by slot.

    Returns a :class:`RunResult`: final fields, diagnostics time series, named errors, wall time and
    compile time, steps, particle-steps per second and a status (``ok`` or the failure with step, time,
    particle and field). A numerical failure is recorded, not raised; bad input raises InputError."""
    if params.get("restart"):
        from .io import read_checkpoint

        ck = read_checkpoint(params["restart"])
        if ck["case"] != case:
            raise InputError(f"checkpoint {params['restart']!r} is a run of case {ck['case']!r}, not {case!r}")
        merged = dict(ck["params"])
        merged.update(params)
        params = merged
        operators = operators or ck["operators"]
        scheme = scheme or ck["scheme"]
    cspec = get_case(case)
    sname = scheme or cspec.scheme
    sspec = get_scheme(sname)
    if cspec.scheme != sspec.name:
        raise InputError(f"case {case!r} is a case of scheme {cspec.scheme!r}, not {sspec.name!r}; "
                         f"cases of {sspec.name!r}: {', '.join(n for n in case_names() if get_case(n).scheme == sname)}")
    p = resolve_params(cspec, sspec, params)
    ops = resolve_operators(sspec, operators)
    sspec.check_operators(ops, p)
    return sspec.run(cspec, p, ops)
