"""Schemes, cases and :func:`simulate`.

Schemes register through the entry-point group ``warp_sph.schemes`` and cases through ``warp_sph.cases`` (an
entry point may give one :class:`CaseSpec` or a list of them), exactly as an outside package would add its own;
the core names no scheme or case. A case is a declaration (geometry, physics, parameters with defaults,
reference solution, named errors); a scheme turns a case and a choice of operators (by slot) into a
:class:`~warp_sph.solver.Solver`, which the core's run loop advances (or, for a scheme that is not time-stepped,
into a :class:`~warp_sph.results.RunResult` directly).
"""

from __future__ import annotations

import difflib
import math
import numbers
import os
import time
import warnings
from dataclasses import dataclass, field, replace
from typing import Any, Callable

import numpy as np

from . import io as run_io
from .errors import InputError, RestartWarning, unknown_name
from .kernels import kernel_names
from .laplacian import laplacian_info
from .registry import Registry, operator_info
from .results import RunResult
from .runloop import RunLoop

#: Words a boolean parameter accepts (anything else is refused)
TRUE_WORDS = ("true", "1", "yes", "on")
FALSE_WORDS = ("false", "0", "no", "off")

#: the kinds of plugin an operator slot can take, each with the lookup of its registry
SLOT_KINDS = {"gradient": operator_info, "laplacian": laplacian_info}


def parse_bool(name: str, value) -> bool:
    """A boolean from True/False, 1/0 or the words true/false, yes/no, on/off (any case); anything else is
    refused, so that a typo never silently becomes False."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, numbers.Integral) and int(value) in (0, 1):
        return bool(value)
    if isinstance(value, str):
        word = value.strip().lower()
        if word in TRUE_WORDS:
            return True
        if word in FALSE_WORDS:
            return False
    raise InputError(f"parameter {name!r} must be a boolean (true/false, yes/no, on/off or 1/0), got {value!r}")


def guess_value(text: str):
    """The value of an untyped command-line string: an int, a float, else the text itself (a parameter's
    declared type decides where one is declared; see :meth:`Param.coerce`)."""
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    return text


@dataclass(frozen=True)
class Param:
    """One parameter: its default, what it means, and the values it accepts.

    ``type`` is bool, int, float or str (default: the default's type; None with a None default: anything).
    ``choices`` is a tuple of allowed values or a callable returning them (registry names); ``low``/``high``
    bound the value inclusively, ``gt``/``lt`` exclusively; floats must be finite unless ``finite=False``.
    Wherever parameters are declared, the older ``(default, description)`` tuple is accepted too: it takes
    the type of its default and, where it overrides a declared Param (a case changing a scheme default), that
    Param's range."""

    default: Any
    description: str = ""
    type: Any = None
    choices: Any = None
    low: float | None = None
    high: float | None = None
    gt: float | None = None
    lt: float | None = None
    finite: bool = True

    def __post_init__(self):
        if self.type is None and self.default is not None:
            object.__setattr__(self, "type", type(self.default))

    def options(self) -> tuple | None:
        if self.choices is None:
            return None
        return tuple(self.choices() if callable(self.choices) else self.choices)

    def describe(self) -> str:
        """The accepted values in words: 'an integer >= 0', 'a number in [0, 0.5)', 'one of 'a' or 'b''."""
        opts = self.options()
        if opts is not None:
            return ", ".join(repr(o) for o in opts[:-1]) + f" or {opts[-1]!r}" if len(opts) > 1 else repr(opts[0])
        if self.type is bool:
            return "a boolean (true/false, yes/no, on/off or 1/0)"
        what = {int: "an integer", float: "a number", str: "text"}.get(self.type, "a value")
        lo = f"[{self.low:g}" if self.low is not None else (f"({self.gt:g}" if self.gt is not None else None)
        hi = f"{self.high:g}]" if self.high is not None else (f"{self.lt:g})" if self.lt is not None else None)
        if lo and hi:
            return f"{what} in {lo}, {hi}"
        if lo:
            return f"{what} {'>=' if self.low is not None else '>'} {lo[1:]}"
        if hi:
            return f"{what} {'<=' if self.high is not None else '<'} {hi[:-1]}"
        return what + (" (finite)" if self.type is float and self.finite else "")

    def _refuse(self, name: str, value, why: str = "") -> InputError:
        what = f" ({self.description})" if self.description else ""
        default = f"; the default is {self.default!r}" if self.default is not None else ""
        hint = ""
        opts = self.options()
        if opts is not None and isinstance(value, str):
            close = difflib.get_close_matches(value, [str(o) for o in opts], n=1, cutoff=0.6)
            hint = f". Did you mean {close[0]!r}?" if close else ""
        return InputError(f"parameter {name} must be {self.describe()}{what}, got {value!r}{why}{default}{hint}")

    def coerce(self, name: str, value):
        """The value converted to the declared type and checked against the declared range or choices; raises
        InputError naming the parameter, what it accepts and its default."""
        if value is None:
            if self.default is None:
                return None
            raise self._refuse(name, value)
        given = value
        t = self.type
        if t is bool:
            try:
                value = parse_bool(name, value)
            except InputError:
                raise self._refuse(name, value) from None
        elif t is int:
            v = value
            if isinstance(v, str):
                v = guess_value(v.strip())
            if isinstance(v, bool) or not isinstance(v, numbers.Real):
                raise self._refuse(name, value)
            if not isinstance(v, numbers.Integral):
                if not (math.isfinite(v) and float(v).is_integer()):
                    raise self._refuse(name, value, " (not a whole number)")
            value = int(v)
        elif t is float:
            v = value
            if isinstance(v, str):
                v = guess_value(v.strip())
            if isinstance(v, bool) or not isinstance(v, numbers.Real):
                raise self._refuse(name, value)
            value = float(v)
            if value != value:
                raise InputError(f"parameter {name} is NaN; give {self.describe()}")
            if self.finite and not math.isfinite(value):
                raise self._refuse(name, value, " (not finite)")
        elif t is str:
            if isinstance(value, bool) or not isinstance(value, (str, numbers.Real)):
                raise self._refuse(name, value)
            value = str(value)
        elif isinstance(value, str):  # undeclared type: the command line's text as a number where it is one
            value = guess_value(value)
        if isinstance(value, float) and value != value:
            raise InputError(f"parameter {name} is NaN; give a number")
        opts = self.options()
        if opts is not None and value not in opts:
            raise self._refuse(name, given)
        if isinstance(value, numbers.Real) and not isinstance(value, bool):
            if ((self.low is not None and not value >= self.low) or (self.high is not None and not value <= self.high)
                    or (self.gt is not None and not value > self.gt) or (self.lt is not None and not value < self.lt)):
                raise self._refuse(name, given)
        return value


def as_param(spec, base: Param | None = None) -> Param:
    """A Param from a Param or a (default, description) tuple; a tuple overriding `base` keeps base's range."""
    if isinstance(spec, Param):
        return spec
    default, description = (tuple(spec) + ("",))[:2]
    if base is not None:
        return replace(base, default=default, description=description or base.description,
                       type=base.type if base.type is not None else (type(default) if default is not None else None))
    return Param(default, description, finite=False)


def param_table(*layers: dict) -> dict:
    """name -> Param of declaration layers, later layers overriding earlier ones (a tuple keeps the range of
    the Param it overrides)."""
    out: dict = {}
    for layer in layers:
        for k, v in layer.items():
            out[k] = as_param(v, out.get(k))
    return out


def _kernel_choices():
    return kernel_names()


#: Parameters every case accepts
COMMON_PARAMS = {
    "dx": Param(None, "initial particle spacing (case default if omitted)", float, gt=0.0),
    "t_end": Param(None, "end time in seconds (case default if omitted)", float, gt=0.0),
    "jitter": Param(0.0, "initial position noise, as a fraction of dx", float, low=0.0, lt=0.5),
    "dtype": Param("float64", "float32 or float64", str, choices=("float32", "float64")),
    "device": Param(None, "Warp device (cpu, cuda, ...)", str),
    "seed": Param(0, "seed of the random initial noise", int, low=0),
    "output": Param("", "HDF5 run file to write (with an .xdmf beside it for ParaView); empty: none", str),
    "output_interval": Param(0.0, "time between field snapshots: the output times are k * interval (0: final "
                                  "fields only)", float, low=0.0),
    "output_fields": Param("", "comma-separated fields to snapshot (empty: all)", str),
    "output_format": Param("xdmf", "viewer files beside the HDF5 run file: xdmf (an .xdmf index into it) or vtu "
                                   "(also one .vtu file per output time and a .pvd series, through meshio)", str,
                           choices=("xdmf", "vtu")),
    "output_dtype": Param("auto", "floating type of the stored fields: auto (the run's dtype), float32 or "
                                  "float64", str, choices=("auto", "float32", "float64")),
    "checkpoint": Param("", "checkpoint file, rewritten atomically every checkpoint_every steps and at the end",
                        str),
    "checkpoint_every": Param(0, "steps between checkpoints (0: only at the end)", int, low=0),
    "restart": Param("", "continue from this checkpoint (case, operators and parameters come from it)", str),
    "progress": Param(False, "print progress (t, % of t_end, elapsed time, ETA) to stderr", bool),
    "max_energy_growth": Param(0.0, "fail when the kinetic energy exceeds this factor times its largest earlier "
                                    "value (0: off; for cases without energy input)", float, low=0.0),
}

#: Parameters of every scheme's particle discretisation (a scheme may change a default)
SPH_PARAMS = {
    "kernel": Param("wendland_c2", "smoothing kernel", str, choices=_kernel_choices),
    "h_factor": Param(1.3, "smoothing length / dx", float, gt=0.0),
}

#: The neighbour-list option of the particle schemes that move their particles (wcsph, sph_ale)
NEIGHBOUR_SKIN = Param(0.15, "neighbour list: every pass iterates a list of the j within (1 + skin) times the search "
                             "radius, refilled on the device when a particle has moved by half the skin (same pairs, "
                             "another summation order than the grid's: round-off differences); the default 0.15 won "
                             "on both devices (bench/README.md: dam-break step 1.41x on an H100, 1.5x per simulated "
                             "second on a 2-core CPU) at capacity x 4 B per particle (40 slots in 2-D, ~142 in 3-D); "
                             "0: every pass queries the grid (the least memory; the differentiable runs always do, "
                             "and a list that would not fit, past 2^29 particles or half the device's free memory, "
                             "falls back to it with a warning)",
                       float, low=0.0, high=2.0)

#: Parameters of the core's run loop, for every time-stepped scheme (a scheme may change a default)
LOOP_PARAMS = {
    "max_steps": Param(0, "stop after this many steps of this run (0: run to t_end)", int, low=0),
    "diag_every": Param(20, "steps between diagnostics and health checks", int, low=1, high=100_000),
    "dt_min": Param(1e-12, "a smaller time step before t_end is a failure", float, gt=0.0),
    "dt_max": Param(1.0, "largest time step", float, gt=0.0),
}

#: Parameters that are about running, not about the numbers: a restart may change them without a warning
RUN_CONTROL = ("t_end", "max_steps", "output", "output_fields", "output_format", "output_dtype", "checkpoint",
               "checkpoint_every", "restart", "progress", "device", "max_energy_growth", "dt_min")
#: Parameters a restart does not take from its checkpoint (the files of the first run are not replaced)
NOT_INHERITED = ("output", "checkpoint", "restart", "progress")


@dataclass(frozen=True)
class CaseSpec:
    """A case: which scheme runs it, its parameters, how to set it up and what it reports.

    ``params`` maps names to :class:`Param` declarations (or ``(default, description)`` tuples); the common
    ones are added. ``check(params)``, where given, refuses combinations the ranges cannot express (a dx larger
    than the domain) with an InputError; it runs before anything is built.

    ``errors(result, params)`` returns every name of ``error_names`` (errors against the case's reference: lower is
    better; NaN where the run does not reach what the error measures) and of ``measure_names`` (quantities that are
    not errors: positions, fitted rates, reference values, end times). ``primary`` is the error studies rank and
    fit orders on unless another is asked for (default: the first error)."""

    name: str
    scheme: str
    summary: str
    params: dict  # case-specific name -> Param or (default, description); common ones are added
    setup: Callable[[dict], Any]  # params -> scheme-specific set-up
    errors: Callable[[Any, dict], dict]  # (result, params) -> {name: value} for the errors and the measures
    error_names: tuple = ()
    reference: str = ""
    measure_names: tuple = ()
    primary: str = ""
    check: Callable[[dict], None] | None = None  # params -> raises InputError for inconsistent combinations

    def __post_init__(self):
        if self.primary and self.primary not in self.error_names:
            raise InputError(f"case {self.name!r}: primary error {self.primary!r} is not one of its errors "
                             f"{self.error_names}")
        if set(self.error_names) & set(self.measure_names):
            raise InputError(f"case {self.name!r}: a name is declared both as an error and as a measure")

    @property
    def primary_error(self) -> str | None:
        return self.primary or (self.error_names[0] if self.error_names else None)

    def all_params(self) -> dict:
        """name -> Param: the common parameters with this case's declarations over them."""
        return param_table(COMMON_PARAMS, self.params)

    def evaluate(self, res, params: dict) -> tuple[dict, dict]:
        """(errors, measures) of a finished run, checked against the declared names."""
        values = self.errors(res, params)
        declared = set(self.error_names) | set(self.measure_names)
        if set(values) != declared:
            raise RuntimeError(f"case {self.name!r} reports {sorted(values)} but declares errors "
                               f"{sorted(self.error_names)} and measures {sorted(self.measure_names)}")
        return ({k: float(values[k]) for k in self.error_names}, {k: float(values[k]) for k in self.measure_names})


@dataclass(frozen=True)
class SchemeSpec:
    """A scheme: its operator slots with defaults, its pairing rules, its parameters, and ``build`` (case, params,
    operators) -> Solver; a scheme that is not time-stepped gives ``run`` (case, params, operators) -> RunResult.

    ``primary_slot`` is the slot a bare operator name sets (``simulate(operators="name")``, ``warp-sph run
    --operator``, the operators of a study; default: the first slot). ``fields`` names what its solver's
    ``fields()`` returns, so that ``output_fields`` is checked before anything is built (empty: checked against
    the solver's fields once it is built)."""

    name: str
    summary: str
    slots: dict  # slot -> (default operator, description)
    check_operators: Callable[[dict, dict], None]  # (operators by slot, params) -> raises InputError
    build: Callable[..., Any] = None
    params: dict = field(default_factory=dict)  # scheme options every case of it accepts
    primary_slot: str = ""  # the slot a bare operator name sets (default: the first slot)
    run: Callable[..., RunResult] = None
    time_stepped: bool = True
    fields: tuple = ()  # the names of the solver's fields() (output_fields is checked against them)
    #: slot -> the kind of plugin it takes, a key of SLOT_KINDS (slots not named here take gradient operators)
    slot_kinds: dict = field(default_factory=dict)
    #: other schemes whose cases this one runs (their set-up objects are what its build() takes)
    case_schemes: tuple = ()

    def runs_cases_of(self, scheme: str) -> bool:
        return scheme == self.name or scheme in self.case_schemes

    def __post_init__(self):
        if (self.build is None) == (self.run is None):
            raise InputError(f"scheme {self.name!r}: give exactly one of build (a time-stepped scheme: returns a "
                             f"Solver) and run (returns a RunResult)")
        object.__setattr__(self, "time_stepped", self.build is not None)
        for slot, kind in self.slot_kinds.items():
            if slot not in self.slots or kind not in SLOT_KINDS:
                raise InputError(f"scheme {self.name!r}: slot_kinds names {slot!r}: {kind!r}; slots are "
                                 f"{sorted(self.slots)}, kinds {sorted(SLOT_KINDS)}")

    def slot_kind(self, slot: str) -> str:
        """The kind of plugin a slot takes ("gradient" or "laplacian")."""
        return self.slot_kinds.get(slot, "gradient")

    def slot_spec(self, slot: str, name: str):
        """The spec of the plugin `name` for `slot`, looked up in the slot's own registry (unknown names refused
        with the list of that registry)."""
        return SLOT_KINDS[self.slot_kind(slot)](name)

    def primary(self) -> str:
        return self.primary_slot or next(iter(self.slots))

    def all_params(self) -> dict:
        """name -> Param: the core's particle (and, time-stepped, loop) parameters with the scheme's over them."""
        return param_table(SPH_PARAMS, LOOP_PARAMS if self.time_stepped else {}, self.params)


SCHEMES = Registry("scheme", "warp_sph.schemes", SchemeSpec)
CASES = Registry("case", "warp_sph.cases", CaseSpec, named=False)


def register_scheme(spec: SchemeSpec) -> SchemeSpec:
    return SCHEMES.add(spec)


def register_case(spec: CaseSpec) -> CaseSpec:
    return CASES.add(spec)


def unregister_case(name: str) -> None:
    CASES.remove(name)


def unregister_scheme(name: str) -> None:
    SCHEMES.remove(name)


def scheme_names() -> list[str]:
    return SCHEMES.names()


def case_names() -> list[str]:
    return CASES.names()


def get_scheme(name: str) -> SchemeSpec:
    return SCHEMES.get(name)


def get_case(name: str) -> CaseSpec:
    return CASES.get(name)


def params_of(case: CaseSpec, scheme: SchemeSpec) -> dict:
    """name -> Param of everything a run of `case` with `scheme` accepts (the case's declarations win)."""
    return param_table(SPH_PARAMS, LOOP_PARAMS if scheme.time_stepped else {}, scheme.params, COMMON_PARAMS,
                       case.params)


def coerce_params(case: CaseSpec, scheme: SchemeSpec, given: dict) -> dict:
    """The given values converted and checked against their declarations (unknown names are refused with
    suggestions); only the given names are returned."""
    table = params_of(case, scheme)
    out = {}
    for k, v in given.items():
        if k not in table:
            raise unknown_name(f"parameter of case {case.name!r}", k, table)
        out[k] = table[k].coerce(k, v)
    return out


def resolve_params(case: CaseSpec, scheme: SchemeSpec, given: dict) -> dict:
    """Every parameter of a run: the declared defaults overlaid with the given values, each converted to its
    declared type and checked against its declared range or choices (the one place parameters are validated),
    then the case's own consistency check."""
    table = params_of(case, scheme)
    values = {k: p.default for k, p in table.items()}
    values.update(given)
    params = {}
    for k, v in values.items():
        if k not in table:
            raise unknown_name(f"parameter of case {case.name!r}", k, table)
        params[k] = table[k].coerce(k, v)
    if case.check is not None:
        case.check(params)
    return params


def as_slots(scheme: SchemeSpec, operators) -> dict:
    """{slot: name} of an operator choice: a bare name is the operator of the scheme's primary slot (the one
    meaning of a bare name: ``simulate(operators="name")``, ``warp-sph run --operator``, a study's operators)."""
    if isinstance(operators, str):
        if not scheme.slots:
            raise InputError(f"scheme {scheme.name!r} has no operator slots; give no operator")
        return {scheme.primary(): operators}
    return dict(operators or {})


def resolve_operators(scheme: SchemeSpec, operators) -> dict:
    """Slot -> operator name, from the scheme defaults with the given choice over them (see :func:`as_slots`)."""
    ops = {slot: default for slot, (default, _) in scheme.slots.items()}
    for slot, name in as_slots(scheme, operators).items():
        if slot not in scheme.slots:
            raise unknown_name(f"operator slot of scheme {scheme.name!r}", slot, scheme.slots)
        scheme.slot_spec(slot, name)
        ops[slot] = name
    return ops


def check_output_fields(names: list, valid, scheme: str) -> None:
    """Refuse an output field the scheme does not have, listing the ones it has."""
    valid = list(valid)
    for f in names:
        if f not in valid:
            raise unknown_name(f"output field of scheme {scheme!r}", f, valid)


def output_field_list(params: dict) -> list:
    return [f.strip() for f in str(params.get("output_fields") or "").split(",") if f.strip()]


def _check_files(p: dict) -> None:
    """Every file the run will write, checked for writability now (bad input: before anything is built)."""
    out, ck = p.get("output") or "", p.get("checkpoint") or ""
    if out:
        run_io.check_writable(out)
        for path in run_io.companion_paths(out, p.get("output_format") or "xdmf"):
            run_io.check_writable(path)
    if ck:
        run_io.check_writable(ck)
    if out and ck and os.path.abspath(out) == os.path.abspath(ck):
        raise InputError(f"output and checkpoint are the same file ({out}); give them different names")
    if p.get("restart") and out and os.path.abspath(out) == os.path.abspath(p["restart"]):
        raise InputError(f"output {out} is the checkpoint this run restarts from: the run file would replace it; "
                         f"choose another --output")


def _merge_restart(case: str, scheme: str | None, operators, params: dict):
    """A restart takes what it is not given from its checkpoint (never the first run's output and checkpoint
    files); returns (scheme, operators, params, restart record)."""
    path = params["restart"]
    ck = run_io.read_checkpoint(path)  # verified (checksum) and kept for the run loop
    if ck["case"] != case:
        raise InputError(f"checkpoint {path!r} is a run of case {ck['case']!r}, not {case!r}")
    if scheme and scheme != ck["scheme"]:
        raise InputError(f"checkpoint {path!r} is a run of scheme {ck['scheme']!r}, not {scheme!r}")
    merged = {k: v for k, v in ck["params"].items() if k not in NOT_INHERITED}
    merged.update(params)
    return ck["scheme"], operators, merged, ck


def _restart_differences(ck: dict, cspec, sspec, p: dict, ops: dict) -> dict:
    """name -> [checkpoint value, this run's value] for the operators and every parameter that changes the
    numbers (warned about, and recorded in the result)."""
    changed = {}
    old = {}
    try:
        old = resolve_params(cspec, sspec, {k: v for k, v in ck["params"].items() if k in params_of(cspec, sspec)})
    except InputError:
        old = dict(ck["params"])
    for k, v in p.items():
        if k in RUN_CONTROL or k not in old:
            continue
        if old[k] != v:
            changed[k] = [old[k], v]
    for slot, name in ops.items():
        if ck["operators"].get(slot) != name:
            changed[f"operator {slot}"] = [ck["operators"].get(slot), name]
    return changed


def _resolve(case: str, scheme: str | None, operators, params: dict):
    """(case spec, scheme spec, parameters, operators) of a call, all checked before anything is built; a restart
    takes what it lacks from its checkpoint."""
    ck = None
    if params.get("restart"):
        scheme, operators, params, ck = _merge_restart(case, scheme, operators, params)
    cspec = get_case(case)
    sname = scheme or cspec.scheme
    sspec = get_scheme(sname)
    if not sspec.runs_cases_of(cspec.scheme):
        raise InputError(f"case {case!r} is a case of scheme {cspec.scheme!r}, not {sspec.name!r}; cases "
                         f"{sspec.name!r} runs: "
                         f"{', '.join(n for n in case_names() if sspec.runs_cases_of(get_case(n).scheme))}")
    p = resolve_params(cspec, sspec, params)
    if ck is not None:  # the checkpoint's operators, with the ones given over them
        operators = {**{k: v for k, v in ck["operators"].items() if k in sspec.slots}, **as_slots(sspec, operators)}
    ops = resolve_operators(sspec, operators)
    sspec.check_operators(ops, p)
    if sspec.fields:
        check_output_fields(output_field_list(p), sspec.fields, sspec.name)
    _check_files(p)
    restart = None
    if ck is not None:
        t_ck = float(ck["clock"][0])
        if float(p["t_end"]) < t_ck:
            raise InputError(f"t_end = {p['t_end']:g} is before the checkpoint's time t = {t_ck:.6g}; give a "
                             f"later --t-end (or none: the first run's {ck['params'].get('t_end')!r})")
        changed = _restart_differences(ck, cspec, sspec, p, ops)
        if changed:
            warnings.warn(f"restart from {params['restart']} with settings that differ from the checkpoint's (the "
                          f"run is not a continuation of the same computation): "
                          + "; ".join(f"{k}: {a!r} -> {b!r}" for k, (a, b) in changed.items()), RestartWarning,
                          stacklevel=3)
        restart = {"from": os.path.abspath(params["restart"]), "time": t_ck, "step": int(ck["counter"]),
                   "changed": changed}
    return cspec, sspec, p, ops, restart


def check_run(case: str, scheme: str | None = None, operators=None, **params) -> tuple:
    """Validate a call of :func:`simulate` without building or running anything: returns (parameters,
    operators) as the run would use them, or raises the InputError the run would raise."""
    _, _, p, ops, _ = _resolve(case, scheme, operators, params)
    return p, ops


def run_solver(case: CaseSpec, scheme: SchemeSpec, params: dict, ops: dict, restart: dict | None = None) -> RunResult:
    """Build the scheme's solver for a case, run it through the core loop, add the case's errors, write files."""
    t_wall0 = time.perf_counter()
    solver = scheme.build(case, params, ops)
    solver.scheme_name = scheme.name
    if not scheme.fields:  # a scheme that does not declare its fields: checked now, before the first step
        check_output_fields(output_field_list(params), solver.fields().keys(), scheme.name)
    loop = RunLoop(solver, params, restart=restart)
    res = loop.execute(t_wall0)
    res.summary = {"graph_capture": loop.capture, "integrator": solver.integrator.name, **solver.summary(res)}
    if restart is not None:
        res.summary["restart"] = dict(restart, steps_run=loop.steps_run)
    if res.status == "ok":
        res.errors, res.measures = case.evaluate(res, params)
    loop.finish(res)
    return res


def simulate(case: str, scheme: str | None = None, operators=None, **params) -> RunResult:
    """Run a case with a scheme (the case's own by default) and operators chosen by slot.

    ``operators`` is {slot: name}, or a bare name for the scheme's primary slot. Returns a :class:`RunResult`:
    final fields, diagnostics time series, named errors, wall time and compile time, steps, particle-steps per
    second and a status (``ok`` or the failure with step, time, particle and field). A numerical failure is
    recorded, not raised; bad input raises InputError before anything is built; Ctrl-C raises
    :class:`~warp_sph.errors.RunInterrupted` (a KeyboardInterrupt) after writing a final checkpoint."""
    cspec, sspec, p, ops, restart = _resolve(case, scheme, operators, params)
    if not sspec.time_stepped:
        return sspec.run(cspec, p, ops)
    return run_solver(cspec, sspec, p, ops, restart)


def build_solver(case: str, scheme: str | None = None, operators=None, **params):
    """The :class:`~warp_sph.solver.Solver` of a case, set up and compiled but not run: its ``rates()`` is one
    right-hand-side evaluation of the initial state (for tests of a single evaluation, and for benchmarks)."""
    cspec, sspec, p, ops, _ = _resolve(case, scheme, operators, params)
    if not sspec.time_stepped:
        raise InputError(f"scheme {sspec.name!r} is not time-stepped: it has no solver; use simulate()")
    solver = sspec.build(cspec, p, ops)
    solver.scheme_name = sspec.name
    return solver
