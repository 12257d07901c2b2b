"""`warp-sph list`, `run`, `verify` and `info`."""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import asdict

import numpy as np

from .._version import __version__, git_revision
from ..base.config import DEFAULT_DEVICE, init
from ..base.errors import InputError
from ..io.checkpoint import read_checkpoint
from ..io.runfile import info
from ..kernels import get_kernel, kernel_names
from ..ops.spec import operator_info, operator_names
from ..run.progress import format_seconds
from ..run.simulate import as_slots, simulate
from ..run.specs import case_names, get_case, get_scheme, scheme_names
from ..tools import docs
from ..tools.verify import VerifyReport, verify
from ..tools.verify_laplacians import laplacian_table, lattice_moments, verify_laplacians
from .common import fmt, load_toml, parse_sets, print_json, progress_default


def _operators(args):
    slots = parse_sets(args.slot, "--slot")
    for k, v in vars(args).items():
        if k.startswith("slot_") and v is not None:
            slots[k[5:]] = v
    if not args.operator:
        return slots or None
    if not slots:
        return args.operator  # a bare name: the scheme's primary slot
    sch = get_scheme(args.scheme or get_case(args.case).scheme)
    return {**as_slots(sch, args.operator), **slots}


def _print_run(res) -> None:
    ops = ", ".join(f"{k} = {v}" for k, v in res.operators.items()) or "(none)"
    print(f"{res.case} [{res.scheme}]: {res.status}, {res.steps} steps to t = {res.time:.6g}, {res.particles} "
          f"particles")
    print(f"  operators: {ops}")
    sm = res.summary or {}
    if sm.get("integrator"):
        print(f"  integrator: {sm['integrator']}")
    print(f"  terms: {fmt(sm.get('terms', []))}")
    if "passes" in sm:
        print(f"  passes: {fmt(sm['passes'])}")
    restart = sm.get("restart")
    steps_run = restart["steps_run"] if restart else res.steps
    print(f"  wall {res.wall_time_s:.2f} s (compile {res.compile_time_s:.2f} s, steps {res.run_time_s:.2f} s), "
          f"{res.particle_steps_per_s:.3g} particle-steps/s over the {steps_run} steps run")
    if restart:
        line = f"  restarted from {restart['from']} at t = {restart['time']:.6g} (step {restart['step']})"
        if restart.get("changed"):
            line += "; changed: " + "; ".join(f"{k} {a!r} -> {b!r}" for k, (a, b) in restart["changed"].items())
        print(line)
    for k, v in res.errors.items():
        print(f"  {k} = {v:.6g}")
    for k, v in res.measures.items():
        print(f"  {k} = {v:.6g} (measure)")
    if res.failure:
        f = res.failure
        print(f"  FAILED at step {f['step']}, t = {f['time']:.6g}: {f['reason']} in {f['field']} of particle "
              f"{f['particle']} (value {fmt(f['value'])}); last good state at t = {f['last_good_time']:.6g}")
    for b in res.suspect:
        where = f" (particle {b['particle']})" if b.get("particle", -1) >= 0 else ""
        print(f"  SUSPECT from step {b['step']}, t = {b['time']:.6g}{where}: {b['reason']}")
    if res.suspect:
        print("  a suspect run finished but broke an accuracy monitor (docs/monitors.md): its numbers are not to be "
              "trusted; --strict makes it a failure")
    if sm.get("output"):
        print(f"  output: {sm['output']} ({sm.get('snapshots', 0)} snapshots)")
    if res.params.get("checkpoint") and res.finished:
        print(f"  checkpoint: {res.params['checkpoint']}")


def _config(path) -> tuple[dict, dict]:
    """(parameters, operators) of a run's TOML file: its keys are --set's (numbers, booleans and strings as TOML
    writes them), an [operators] table {slot = name} the operators."""
    cfg = load_toml(path)
    ops = cfg.pop("operators", {})
    if not isinstance(ops, dict) or not all(isinstance(v, str) for v in ops.values()):
        raise InputError(f"config file {path!r}: [operators] must map slots to operator names (divergence = "
                         f"\"classic\")")
    for k, v in cfg.items():
        if isinstance(v, (dict, list)):
            raise InputError(f"config file {path!r}: {k!r} must be a number, boolean or string (the keys of "
                             f"--set), not a table or list")
    return {k.replace("-", "_"): v for k, v in cfg.items()}, ops


def cmd_run(args) -> int:
    cfg, cfg_ops = _config(args.config) if args.config else ({}, {})
    params = {**cfg, **parse_sets(args.set)}
    for k in ("dx", "t_end", "jitter", "dtype", "device", "output", "output_interval", "output_fields",
              "output_format", "checkpoint", "checkpoint_every", "restart"):
        v = getattr(args, k)
        if v is not None:
            params[k] = v
    params["progress"] = progress_default(args)
    if args.overwrite:
        params["overwrite"] = True
    if args.strict:
        params["strict"] = True
    if args.restart and not args.output:
        try:
            first = read_checkpoint(args.restart).get("output")
        except InputError:
            first = None
        if first:
            sys.stderr.write(f"warp-sph: note: this restart writes no run file (the checkpointed run wrote {first}; "
                             f"give --output FILE, that file to continue it)\n")
    ops = _operators(args)
    if cfg_ops:  # the command line's operators over the file's
        ops = {**cfg_ops, **(as_slots(get_scheme(args.scheme or get_case(args.case).scheme), ops) if ops else {})}
    res = simulate(args.case, scheme=args.scheme, operators=ops, **params)
    if args.json:
        print_json(res.to_dict())
    else:
        _print_run(res)
    return 0 if res.finished else 1


def cmd_verify(args) -> int:
    if args.levels < 2:
        raise InputError(f"--levels must be >= 2 (the observed order is fitted over the refinement levels), got "
                         f"{args.levels}")
    if args.moments:
        rows = lattice_moments(dims=tuple(args.dims), dtype=args.dtype, device=args.device)
        if args.json:
            print_json({"moments": rows})
        else:
            print("lattice quadrature moments at fixed h/dx (1 in the continuum; they do not fall under refinement):")
            print(f"{'kernel':16s} {'d':>1s} {'h/dx':>5s} {'first moment':>13s} {'Morris n':>9s}")
            for r in rows:
                print(f"{r['kernel']:16s} {r['dim']:1d} {r['h_dx']:5.2f} {r['first_moment']:13.5f} "
                      f"{r['laplacian_moment']:9.5f}")
        return 0
    if args.laplacians is not None:
        lrows = verify_laplacians(args.laplacians or None, dims=tuple(args.dims), kernel=args.kernel,
                                  dtype=args.dtype, device=args.device, levels=args.levels)
        bad = any(v == "FAIL" for r in lrows for v in r.checks.values())
        if args.json:
            print_json({"laplacians": [asdict(r) for r in lrows], "ok": not bad})
        else:
            print(laplacian_table(lrows))
        return 1 if bad else 0
    names = args.operators or operator_names()
    for name in names:
        operator_info(name)
    get_kernel(args.kernel)
    show = progress_default(args)
    t0 = time.perf_counter()
    reports = []
    for k, name in enumerate(names, 1):
        if show:
            sys.stderr.write(f"[verify {k}/{len(names)}] {name} (the first use of a variant compiles it, ~10 s)...\n")
        reports.append(verify(name, dims=tuple(args.dims), kernel=args.kernel, dtype=args.dtype, device=args.device,
                              levels=args.levels, full=args.full))
        if show:
            el = time.perf_counter() - t0
            sys.stderr.write(f"[verify {k}/{len(names)}, {100 * k / len(names):.0f} %, elapsed {format_seconds(el)}, "
                             f"ETA {format_seconds(el * (len(names) - k) / k)}] {name}: "
                             f"{'ok' if reports[-1].ok else 'FAILED'}\n")
    first = reports[0]
    report = VerifyReport([r for rep in reports for r in rep.rows], first.kernel, first.dtype, first.device,
                          first.tolerances)
    if args.json:
        print_json(report.to_dict())
    else:
        print(report.table())
    return 0 if report.ok else 1


def library_info() -> dict:
    """What this installation is: versions, the git revision it was built from, devices, registries."""
    import platform

    import warp as wp

    init()
    return {"warp_sph": __version__, "git_revision": git_revision(), "warp": wp.__version__,
            "numpy": np.__version__, "python": sys.version.split()[0], "platform": platform.platform(),
            "default_device": DEFAULT_DEVICE, "devices": [d.alias for d in wp.get_devices()],
            "operators": operator_names(), "kernels": kernel_names(), "schemes": scheme_names(),
            "cases": case_names()}


def cmd_info(args) -> int:
    d = info(args.file) if args.file else library_info()
    if args.json:
        print_json(d)
    else:
        for k, v in d.items():
            print(f"{k:18s} {fmt(v)}")
    return 0


def cmd_docs(args) -> int:
    """The documentation's generated tables: --check lists the stale files (exit 1), --write rewrites them."""
    root = args.root
    if not os.path.isfile(os.path.join(root, "README.md")):
        raise InputError(f"{root!r} is not the repository root (no README.md there); run from the warp-sph checkout "
                         f"or pass --root DIR")
    if args.write:
        written = docs.write(root)
        print("\n".join(f"wrote {p}" for p in written) or "the generated tables are up to date")
        return 0
    changed = sorted(docs.stale(root))
    if changed:
        print("stale generated tables (run `warp-sph docs --write`): " + ", ".join(changed))
        return 1
    print("the generated tables are up to date")
    return 0


# --------------------------------------------------------------------------------------------- parsers


def add_verify_parser(sub, progress_help: str) -> None:
    """`warp-sph verify`."""
    v = sub.add_parser("verify", help="check every declared operator property on lattice, jittered, graded and "
                       "truncated sets; exit 1 if one fails")
    v.add_argument("operators", nargs="*", metavar="NAME", help="operators to verify (default: all registered)")
    v.add_argument("--kernel", default="wendland_c2", help="smoothing kernel (default wendland_c2)")
    v.add_argument("--dims", type=int, nargs="+", default=[1, 2, 3], choices=[1, 2, 3], help="dimensions")
    v.add_argument("--dtype", default="float64", choices=["float32", "float64"],
                   help="float64 checks identities to round-off (default); float32 uses looser tolerances")
    v.add_argument("--device", default=None, help="Warp device: cpu, cuda, cuda:0 ... (default cpu, or "
                   "$WARP_SPH_DEVICE)")
    v.add_argument("--levels", type=int, default=3, help="refinement levels for the observed order (>= 2; default 3)")
    v.add_argument("--full", action="store_true", help="also the observed orders in 3-D (a second, larger 3-D set "
                   "per operator: the slow part, about a minute more)")
    v.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None, help=progress_help)
    v.add_argument("--json", action="store_true", help="machine-readable output on stdout")
    v.add_argument("--laplacians", nargs="*", default=None, metavar="NAME", help="verify Laplacian plugins instead "
                   "(default with no name: all registered): symmetry, conservation, dissipation, exactness for "
                   "quadratics, observed order")
    v.add_argument("--moments", action="store_true", help="print the lattice quadrature moments (first moment of "
                   "the gradient, second moment of the Morris Laplacian) per kernel and h/dx instead")
    v.set_defaults(func=cmd_verify)


def add_run_parser(sub, progress_help: str) -> None:
    """`warp-sph run`."""
    r = sub.add_parser("run", help="run a case with a scheme; --json prints one JSON object; exit 1 on a numerical "
                       "failure (the result still reports what was computed)")
    r.add_argument("case", help="case name (see `warp-sph list`)")
    r.add_argument("--scheme", default=None, help="scheme (default: the case's own)")
    r.add_argument("--operator", default=None, metavar="NAME", help="operator of the scheme's primary slot (wcsph: "
                   "pressure_gradient, shallow_water: flux), as in `study --operators`; other slots keep their "
                   "defaults unless --slot sets them")
    r.add_argument("--slot", action="append", metavar="SLOT=NAME", help="operator for one slot (repeatable)")
    r.add_argument("--config", default=None, metavar="FILE.toml", help="parameters as TOML, the keys of --set "
                   "(and an [operators] table of slot = name); the command line's values override it")
    try:
        slot_names = sorted({s for n in scheme_names() for s in get_scheme(n).slots})
    except InputError:
        slot_names = []
    for slot in slot_names:
        r.add_argument(f"--{slot.replace('_', '-')}", dest=f"slot_{slot}", default=None, metavar="NAME",
                       help=f"operator for the {slot!r} slot")
    r.add_argument("--dx", type=float, default=None, help="initial particle spacing")
    r.add_argument("--t-end", dest="t_end", type=float, default=None, help="end time")
    r.add_argument("--jitter", type=float, default=None, help="initial position noise, fraction of dx, in [0, 0.5)")
    r.add_argument("--dtype", default=None, choices=["float32", "float64"], help="floating type of the run")
    r.add_argument("--device", default=None, help="Warp device (cpu, cuda, ...)")
    r.add_argument("--set", action="append", metavar="KEY=VALUE", help="any case or scheme parameter (repeatable; "
                   "`warp-sph list` shows what each accepts)")
    r.add_argument("--output", default=None, metavar="FILE.h5", help="HDF5 run file (+ .xdmf for ParaView)")
    r.add_argument("--output-interval", dest="output_interval", type=float, default=None,
                   help="time between field snapshots: the output times are k * interval (default: final fields only)")
    r.add_argument("--fields", dest="output_fields", default=None, help="comma-separated fields to snapshot "
                   "(default: all; an unknown name is refused with the valid ones)")
    r.add_argument("--format", dest="output_format", default=None, choices=["xdmf", "vtu", "h5md"],
                   help="files beside the run file: xdmf (default), vtu (also .vtu files and a .pvd series) or h5md "
                        "(also the trajectory in the H5MD layout, <run>.h5md)")
    r.add_argument("--checkpoint", default=None, metavar="FILE.h5", help="checkpoint file (atomic rewrites)")
    r.add_argument("--checkpoint-every", dest="checkpoint_every", type=int, default=None, help="steps between "
                   "checkpoints (default: only at the end)")
    r.add_argument("--restart", default=None, metavar="FILE.h5", help="continue the run saved in this checkpoint "
                   "(it writes no file unless --output / --checkpoint are given)")
    r.add_argument("--strict", action="store_true", help="a broken accuracy monitor (docs/monitors.md) fails the run "
                   "(exit 1) instead of ending it 'suspect' (exit 0)")
    r.add_argument("--overwrite", action="store_true", help="replace an existing --output / --checkpoint file of "
                   "another run (default: refused; a restart always writes into the files of the run it continues)")
    r.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None, help=progress_help)
    r.add_argument("--json", action="store_true", help="one JSON object on stdout")
    r.set_defaults(func=cmd_run)


def add_info_parser(sub, progress_help: str) -> None:
    """`warp-sph info`."""
    inf = sub.add_parser("info", help="summary of a run, checkpoint or study file; without a file, of this "
                         "installation (version, git revision, devices)")
    inf.add_argument("file", nargs="?", default=None, help="a run file, checkpoint or study.h5 (default: none, "
                     "describe the installation)")
    inf.add_argument("--json", action="store_true", help="machine-readable output on stdout")
    inf.set_defaults(func=cmd_info)


def add_docs_parser(sub, progress_help: str) -> None:
    """`warp-sph docs`."""
    d = sub.add_parser("docs", help="the documentation's tables generated from the registries (operators, "
                       "Laplacians, schemes, cases, docs/parameters.md): check them (default) or rewrite them")
    d.add_argument("--write", action="store_true", help="rewrite the stale tables (default: check, exit 1 if stale)")
    d.add_argument("--root", default=".", help="the repository root (default: the current folder)")
    d.set_defaults(func=cmd_docs)
