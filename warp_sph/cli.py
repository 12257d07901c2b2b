"""The `warp-sph` command line.

Exit codes: 0 success, 1 a declared property failed verification (numerical failure), 2 bad input.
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
    if args.json:
        print(json.dumps({"operators": ops, "kernels": kernels}, indent=1))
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
    return 0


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
