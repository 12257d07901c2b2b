""":func:`simulate`: a case run by a scheme with operators chosen by slot; :func:`build_solver`, its solver
without the run; parameter resolution (defaults, validation, restarts) before anything is compiled."""

from __future__ import annotations

import os
import time
import warnings

from ..base.config import resolve_device
from ..base.errors import InputError, RestartWarning, unknown_name
from ..base.smoke import smoke_steps
from ..io.atomic import check_writable, companion_paths
from ..io.checkpoint import read_checkpoint
from ..io.results import RunResult
from ..io.runfile import run_file_id
from ..neighbours.grid import free_memory
from .loop import RunLoop
from .params import COMMON_PARAMS, LOOP_PARAMS, NOT_INHERITED, RUN_CONTROL, SPH_PARAMS, param_table
from .specs import CaseSpec, SchemeSpec, case_names, get_case, get_scheme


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
    if operators is not None and not isinstance(operators, dict):
        raise InputError(f"operators must be a name (the {scheme.name} scheme's primary slot, "
                         f"{scheme.primary() if scheme.slots else 'none'}) or a {{slot: name}} dict, got "
                         f"{operators!r}; a study takes lists (warp_sph.study(cases, operators=[...]))")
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


def _refuse_replacing(path: str, flag: str, continues: str | None, overwrite: bool) -> None:
    """An existing file at path is replaced only where it belongs to the run this one continues (its run id is the
    checkpoint's: `continues`) or where the caller asked for it (overwrite)."""
    if overwrite or not os.path.exists(path):
        return
    rid = run_file_id(path)
    if rid is not None and rid == continues:
        return
    what = f"a file of another run (run id {rid})" if rid else "a file that is not a warp-sph run or checkpoint"
    raise InputError(f"{path} exists: {what}, which this run would replace; pass --overwrite (overwrite=True) to "
                     f"replace it, or choose another {flag}")


def _check_files(p: dict, continues: str | None = None) -> None:
    """Every file the run will write, checked now (bad input: before anything is built): writable, and not a file of
    another run unless overwrite is asked (continues: the run id of the checkpoint a restart continues)."""
    out, ck = p.get("output") or "", p.get("checkpoint") or ""
    overwrite = bool(p.get("overwrite"))
    if out:
        check_writable(out)
        _refuse_replacing(out, "--output", continues, overwrite)
        for path in companion_paths(out, p.get("output_format") or "xdmf"):
            check_writable(path)
    if ck:
        check_writable(ck)
        _refuse_replacing(ck, "--checkpoint", continues, overwrite)
    if out and ck and os.path.abspath(out) == os.path.abspath(ck):
        raise InputError(f"output and checkpoint are the same file ({out}); give them different names")
    if p.get("restart") and out and os.path.abspath(out) == os.path.abspath(p["restart"]):
        raise InputError(f"output {out} is the checkpoint this run restarts from: the run file would replace it; "
                         f"choose another --output")


def _merge_restart(case: str, scheme: str | None, operators, params: dict):
    """A restart takes what it is not given from its checkpoint (never the first run's output and checkpoint
    files); returns (scheme, operators, params, restart record)."""
    path = params["restart"]
    ck = read_checkpoint(path)  # verified (checksum) and kept for the run loop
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


#: a run is refused where its estimated memory exceeds this fraction of what the device has free
MEMORY_FRACTION = 0.8


def check_memory(cspec, sspec, p: dict) -> None:
    """Refuse, before anything is built, a run whose particles (the scheme's estimate from a coarse set-up) would
    not fit on its device: the count, the bytes and the largest dx that fits."""
    if sspec.particles is None:
        return
    n, dim = sspec.particles(cspec, p)
    per = int(sspec.bytes_per_particle.get(dim, 0))
    free = free_memory(resolve_device(p.get("device")))
    if not (per and free and n):
        return
    need = n * per
    if need <= MEMORY_FRACTION * free:
        return
    dx = float(p["dx"])
    fits = dx * (need / (MEMORY_FRACTION * free)) ** (1.0 / dim)
    raise InputError(f"case {cspec.name!r} at dx = {dx:g} would have about {n:.3g} particles, about "
                     f"{need / 2**30:.3g} GiB at {per} B per particle ({sspec.name}, {dim}-D), more than "
                     f"{MEMORY_FRACTION:.0%} of the {free / 2**30:.3g} GiB free on {resolve_device(p.get('device'))}; "
                     f"use dx >= {fits:.3g} (or a device with more memory)")


def resolve_run(case: str, scheme: str | None, operators, params: dict):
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
    _check_files(p, ck.get("run_id") if ck is not None else None)
    check_memory(cspec, sspec, p)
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
    _, _, p, ops, _ = resolve_run(case, scheme, operators, params)
    return p, ops


def run_solver(case: CaseSpec, scheme: SchemeSpec, params: dict, ops: dict, restart: dict | None = None) -> RunResult:
    """Build the scheme's solver for a case, run it through the core loop, add the case's errors, write files."""
    t_wall0 = time.perf_counter()
    loop = make_loop(case, scheme, params, ops, restart)
    return complete_run(case, loop, loop.execute(t_wall0), params, restart)


def make_loop(case: CaseSpec, scheme: SchemeSpec, params: dict, ops: dict, restart: dict | None) -> RunLoop:
    """The scheme's solver for a case, built, and the core loop that will run it (not started)."""
    solver = scheme.build(case, params, ops)
    solver.scheme_name = scheme.name
    if not scheme.fields:  # a scheme that does not declare its fields: checked now, before the first step
        check_output_fields(output_field_list(params), solver.fields().keys(), scheme.name)
    return RunLoop(solver, params, restart=restart)


def cap_smoke_steps(scheme: SchemeSpec, params: dict) -> None:
    """WARP_SPH_SMOKE: a short run of a time-stepped scheme, as the docs' snippets run in the tests."""
    cap = smoke_steps()
    if cap and scheme.time_stepped:
        params["max_steps"] = min(int(params["max_steps"]) or cap, cap)


def complete_run(case: CaseSpec, loop: RunLoop, res: RunResult, params: dict, restart: dict | None) -> RunResult:
    """A run's result made whole: the summary, the case's errors (a finished run's: a suspect run's too, which a
    study shows and never ranks: tools/analysis.py) and its files."""
    solver = loop.solver
    res.summary = {"graph_capture": loop.capture, "integrator": solver.integrator.name, **solver.summary(res)}
    if restart is not None:
        res.summary["restart"] = dict(restart, steps_run=loop.steps_run)
    if res.finished:
        res.errors, res.measures = case.evaluate(res, params)
    loop.finish(res)
    return res


def simulate(case: str, scheme: str | None = None, operators=None, **params) -> RunResult:
    """Run a case with a scheme (the case's own by default) and operators chosen by slot.

    ``operators`` is {slot: name}, or a bare name for the scheme's primary slot. Returns a :class:`RunResult`:
    final fields, diagnostics time series, named errors, wall time and compile time, steps, particle-steps per
    second and a status (``ok`` or the failure with step, time, particle and field). A numerical failure is
    recorded, not raised; bad input raises InputError before anything is built; Ctrl-C raises
    :class:`~warp_sph.RunInterrupted` (a KeyboardInterrupt) after writing a final checkpoint."""
    cspec, sspec, p, ops, restart = resolve_run(case, scheme, operators, params)
    cap_smoke_steps(sspec, p)
    if not sspec.time_stepped:
        return sspec.run(cspec, p, ops)
    return run_solver(cspec, sspec, p, ops, restart)


def build_solver(case: str, scheme: str | None = None, operators=None, **params):
    """The :class:`~warp_sph.Solver` of a case, set up and compiled but not run: its ``rates()`` is one
    right-hand-side evaluation of the initial state (for tests of a single evaluation, and for benchmarks)."""
    cspec, sspec, p, ops, _ = resolve_run(case, scheme, operators, params)
    if not sspec.time_stepped:
        raise InputError(f"scheme {sspec.name!r} is not time-stepped: it has no solver; use simulate()")
    solver = sspec.build(cspec, p, ops)
    solver.scheme_name = sspec.name
    return solver
