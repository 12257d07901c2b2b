"""The `warp-sph` command line.

Exit codes: 0 success, 1 numerical failure (a run that blew up, a declared property that does not
hold), 2 bad input.
"""

from __future__ import annotations

import argparse
import json
import sys

from .errors import InputError


def _cmd_list(args) -> int:
    from .kernels import get_kernel, kernel_names
    from .registry import operator_info, operator_names

    ops = []
    for name in operator_names():
        spec = operator_info(name)
        ops.append({"name": name, "summary": spec.summary, "formula": spec.formula, **spec.properties()})
    kernels = [{"name": k, "support": get_kernel(k).support, "summary": get_kernel(k).summary} for k in kernel_names()]
    from .simulation import case_names, get_case, get_scheme, scheme_names

    schemes = [{"name": n, "summary": get_scheme(n).summary,
                "slots": {k: {"default": v[0], "description": v[1]} for k, v in get_scheme(n).slots.items()},
                "params": {k: {"default": v[0], "description": v[1]} for k, v in get_scheme(n).params.items()}}
               for n in scheme_names()]
    cases = [{"name": n, "scheme": get_case(n).scheme, "summary": get_case(n).summary,
              "errors": list(get_case(n).error_names),
              "params": {k: {"default": v[0], "description": v[1]} for k, v in get_case(n).all_params().items()}}
             for n in case_names()]
    if args.json:
        print(json.dumps({"operators": ops, "kernels": kernels, "schemes": schemes, "cases": cases}, indent=1))
        return 0
    print("operators:")
    for o in ops:
        flags = [f for f in ("exact_constant", "exact_linear", "conservative", "needs_grad_h", "needs_correction")
                 if o[f]]
        adj = f", adjoint {o['adjoint']}" if o["adjoint"] else ""
        print(f"  {o['name']:26s} {o['summary']}")
        print(f"  {'':26s}   {o['formula']}  [{', '.join(flags) or 'no guarantees'}{adj}]")
    print("smoothing kernels:")
    for k in kernels:
        print(f"  {k['name']:26s} {k['summary']}")
    print("schemes:")
    for sc in schemes:
        print(f"  {sc['name']:26s} {sc['summary']}")
        for slot, v in sc["slots"].items():
            print(f"  {'':26s}   operator slot {slot} (default {v['default']}): {v['description']}")
        for k, v in sc["params"].items():
            print(f"  {'':26s}   {k} = {v['default']!r}: {v['description']}")
    print("cases:")
    for c in cases:
        print(f"  {c['name']:26s} [{c['scheme']}] {c['summary']}; errors: {', '.join(c['errors'])}")
        for k, v in c["params"].items():
            print(f"  {'':26s}   {k} = {v['default']!r}: {v['description']}")
    return 0


def _parse_value(text: str):
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    if text.lower() in ("true", "false"):
        return text.lower() == "true"
    return text


def _cmd_run(args) -> int:
    from .simulation import simulate

    params = {}
    for item in args.set or []:
        if "=" not in item:
            raise InputError(f"--set expects KEY=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        params[k.strip().replace("-", "_")] = _parse_value(v.strip())
    for k in ("dx", "t_end", "jitter", "dtype", "device"):
        v = getattr(args, k)
        if v is not None:
            params[k] = v
    operators = {}
    if args.operator:
        operators = args.operator
    slots = {}
    for item in args.slot or []:
        if "=" not in item:
            raise InputError(f"--slot expects SLOT=NAME, got {item!r}")
        k, v = item.split("=", 1)
        slots[k.strip().replace("-", "_")] = v.strip()
    for k, v in vars(args).items():
        if k.startswith("slot_") and v is not None:
            slots[k[5:]] = v
    if slots:
        if isinstance(operators, str):
            from .simulation import get_case, get_scheme

            sch = get_scheme(args.scheme or get_case(args.case).scheme)
            operators = {s: operators for s in sch.slots}
        operators = {**(operators or {}), **slots}
    res = simulate(args.case, scheme=args.scheme, operators=operators or None, **params)
    if args.json:
        print(res.to_json())
    else:
        print(f"{res.case} [{res.scheme}] operators {res.operators}: {res.status}, {res.steps} steps to t = "
              f"{res.time:.6g}, {res.particles} particles, wall {res.wall_time_s:.2f} s (compile "
              f"{res.compile_time_s:.2f} s), {res.particle_steps_per_s:.3g} particle-steps/s")
        for k, v in res.errors.items():
            print(f"  {k} = {v:.6g}")
        if res.failure:
            f = res.failure
            print(f"  FAILED at step {f['step']}, t = {f['time']:.6g}: {f['reason']} in {f['field']} of particle "
                  f"{f['particle']} (value {f['value']!r}); last good state at t = {f['last_good_time']:.6g}")
    return 0 if res.status == "ok" else 1


def _cmd_verify(args) -> int:
    from .verify import verify

    report = verify(args.operators or None, dims=tuple(args.dims), kernel=args.kernel, dtype=args.dtype,
                    device=args.device, levels=args.levels)
    if args.json:
        print(report.to_json())
    else:
        print(report.table())
    return 0 if report.ok else 1


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="warp-sph", description="SPH gradient operators on NVIDIA Warp: list the "
                                "registered plugins, verify their declared properties.")
    sub = p.add_subparsers(dest="command", required=True)

    q = sub.add_parser("list", help="registered operators and smoothing kernels with their declared properties")
    q.add_argument("--json", action="store_true", help="machine-readable output on stdout")
    q.set_defaults(func=_cmd_list)

    v = sub.add_parser("verify", help="check every declared operator property on lattice, jittered, graded and "
                       "truncated sets; exit 1 if one fails")
    v.add_argument("operators", nargs="*", metavar="NAME", help="operators to verify (default: all registered)")
    v.add_argument("--kernel", default="wendland_c2", help="smoothing kernel (default wendland_c2)")
    v.add_argument("--dims", type=int, nargs="+", default=[1, 2, 3], choices=[1, 2, 3], help="dimensions")
    v.add_argument("--dtype", default="float64", choices=["float32", "float64"],
                   help="float64 checks identities to round-off (default); float32 uses looser tolerances")
    v.add_argument("--device", default=None, help="Warp device: cpu, cuda, cuda:0 ... (default cpu, or "
                   "$WARP_SPH_DEVICE)")
    v.add_argument("--levels", type=int, default=3, help="refinement levels for the observed order (default 3)")
    v.add_argument("--json", action="store_true", help="machine-readable output on stdout")
    v.set_defaults(func=_cmd_verify)

    r = sub.add_parser("run", help="run a case with a scheme; --json prints one JSON object; exit 1 on a numerical "
                       "failure (the result still reports what was computed)")
    r.add_argument("case", help="case name (see `warp-sph list`)")
    r.add_argument("--scheme", default=None, help="scheme (default: the case's own)")
    r.add_argument("--operator", default=None, help="operator for every operator slot of the scheme")
    r.add_argument("--slot", action="append", metavar="SLOT=NAME", help="operator for one slot (repeatable)")
    try:
        from .simulation import get_scheme, scheme_names

        slot_names = sorted({s for n in scheme_names() for s in get_scheme(n).slots})
    except InputError:
        slot_names = []
    for slot in slot_names:
        r.add_argument(f"--{slot.replace('_', '-')}", dest=f"slot_{slot}", default=None, metavar="NAME",
                       help=f"operator for the {slot!r} slot")
    r.add_argument("--dx", type=float, default=None, help="initial particle spacing")
    r.add_argument("--t-end", dest="t_end", type=float, default=None, help="end time")
    r.add_argument("--jitter", type=float, default=None, help="initial position noise, fraction of dx")
    r.add_argument("--dtype", default=None, choices=["float32", "float64"])
    r.add_argument("--device", default=None, help="Warp device (cpu, cuda, ...)")
    r.add_argument("--set", action="append", metavar="KEY=VALUE", help="any case or scheme parameter (repeatable)")
    r.add_argument("--json", action="store_true", help="one JSON object on stdout")
    r.set_defaults(func=_cmd_run)
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except InputError as exc:
        print(f"warp-sph: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
