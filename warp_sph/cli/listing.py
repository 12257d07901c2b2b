"""`warp-sph list [NAME]`: what is registered, compactly; one plugin, scheme or case in full; the parameters a
case takes (also after `warp-sph run CASE --help`)."""

from __future__ import annotations

from ..base.errors import InputError, unknown_name
from ..kernels import get_kernel, kernel_names
from ..ops.spec import laplacian_info, laplacian_names, operator_info, operator_names
from ..run.params import param_table
from ..run.specs import case_names, get_case, get_scheme, scheme_names
from .common import fmt, param_entry, print_json


def _operator(name: str) -> dict:
    spec = operator_info(name)
    return {"kind": "operator", "name": name, "summary": spec.summary, "formula": spec.formula,
            "reference": spec.reference, **spec.properties()}


def _laplacian(name: str) -> dict:
    spec = laplacian_info(name)
    return {"kind": "laplacian", "name": name, "summary": spec.summary, "formula": spec.formula, **spec.properties()}


def _kernel(name: str) -> dict:
    k = get_kernel(name)
    return {"kind": "kernel", "name": name, "support": k.support, "summary": k.summary}


def _scheme(name: str) -> dict:
    s = get_scheme(name)
    return {"kind": "scheme", "name": name, "summary": s.summary, "primary_slot": s.primary() if s.slots else None,
            "slots": {k: {"default": v[0], "description": v[1]} for k, v in s.slots.items()},
            "params": {k: param_entry(v) for k, v in param_table(s.params).items()}, "fields": list(s.fields)}


def _case(name: str) -> dict:
    c = get_case(name)
    scheme = get_scheme(c.scheme)
    return {"kind": "case", "name": name, "scheme": c.scheme, "summary": c.summary, "reference": c.reference,
            "primary_error": c.primary_error, "errors": list(c.error_names), "measures": list(c.measure_names),
            "units": c.units or "unstated",
            "params": {k: param_entry(v) for k, v in c.all_params().items()},
            "scheme_params": {k: param_entry(v) for k, v in param_table(scheme.params).items() if k not in c.params},
            "runs_with": [n for n in scheme_names() if get_scheme(n).runs_cases_of(c.scheme)]}


def everything() -> dict:
    return {"operators": [_operator(n) for n in operator_names()],
            "laplacians": [_laplacian(n) for n in laplacian_names()],
            "kernels": [_kernel(n) for n in kernel_names()], "schemes": [_scheme(n) for n in scheme_names()],
            "cases": [_case(n) for n in case_names()]}


def lookup(name: str) -> dict:
    """One registered name in full: a case, scheme, operator, Laplacian or smoothing kernel."""
    for names, make in ((case_names(), _case), (scheme_names(), _scheme), (operator_names(), _operator),
                        (laplacian_names(), _laplacian), (kernel_names(), _kernel)):
        if name in names:
            return make(name)
    known = case_names() + scheme_names() + operator_names() + laplacian_names() + kernel_names()
    raise unknown_name("case, scheme, operator, Laplacian or kernel", name, known)


def _params_text(params: dict, indent: str = "  ") -> list[str]:
    return [f"{indent}{k} = {fmt(v['default'])}: {v['description']} [{v['accepts']}]" for k, v in params.items()]


def case_text(entry: dict) -> str:
    lines = [f"{entry['name']} [{entry['scheme']}; runs with: {', '.join(entry['runs_with'])}]: {entry['summary']}",
             f"  reference: {entry['reference'] or '-'}",
             f"  errors: {', '.join(entry['errors'])} (primary: {entry['primary_error']})",
             f"  measures: {', '.join(entry['measures']) or '-'}",
             f"  units: {entry['units']}",
             "  parameters (--set KEY=VALUE, or a --config TOML file with the same keys):"]
    lines += _params_text(entry["params"], "    ")
    if entry["scheme_params"]:
        lines.append(f"  parameters of the {entry['scheme']} scheme:")
        lines += _params_text(entry["scheme_params"], "    ")
    return "\n".join(lines)


def _entry_text(entry: dict) -> str:
    if entry["kind"] == "case":
        return case_text(entry)
    head = f"{entry['name']} ({entry['kind']}): {entry['summary']}"
    if entry["kind"] == "scheme":
        lines = [head]
        for slot, v in entry["slots"].items():
            primary = " (primary: --operator sets it)" if slot == entry["primary_slot"] else ""
            lines.append(f"  operator slot {slot}{primary}, default {v['default']}: {v['description']}")
        lines.append("  parameters:")
        return "\n".join(lines + _params_text(entry["params"], "    "))
    lines = [head] + [f"  {k}: {fmt(v)}" for k, v in entry.items() if k not in ("kind", "name", "summary")]
    return "\n".join(lines)


def _compact(all_: dict) -> str:
    lines = ["operators (weak / strong gradients; `warp-sph list NAME` for one in full):"]
    for o in all_["operators"]:
        flags = [f for f in ("exact_constant", "exact_linear", "conservative") if o.get(f)]
        adj = f"; adjoint {o['adjoint']}" if o["adjoint"] else ""
        lines.append(f"  {o['name']:26s} {o['summary']} [{', '.join(flags) or 'no guarantees'}{adj}]")
    lines.append("laplacians (the viscosity slot):")
    lines += [f"  {o['name']:26s} {o['summary']}" for o in all_["laplacians"]]
    lines.append("smoothing kernels: " + ", ".join(k["name"] for k in all_["kernels"]))
    lines.append("schemes (`warp-sph list SCHEME` for their parameters):")
    for sc in all_["schemes"]:
        slots = ", ".join(f"{k}={v['default']}" for k, v in sc["slots"].items())
        lines.append(f"  {sc['name']:26s} {sc['summary']} (slots: {slots})")
    lines.append("cases (`warp-sph list CASE` or `warp-sph run CASE --help` for their parameters):")
    lines += [f"  {c['name']:26s} [{c['scheme']}] {c['summary']}" for c in all_["cases"]]
    lines.append("(`warp-sph list --all` prints every parameter of every scheme and case; --json is machine-readable)")
    return "\n".join(lines)


def cmd_list(args) -> int:
    if args.name:
        entries = [lookup(n) for n in args.name]
        if args.json:
            print_json(entries[0] if len(entries) == 1 else entries)
        else:
            print("\n\n".join(_entry_text(e) for e in entries))
        return 0
    all_ = everything()
    if args.json:
        print_json(all_)
    elif args.all:
        print("\n\n".join(_entry_text(e) for group in all_.values() for e in group))
    else:
        print(_compact(all_))
    return 0


def add_list_parser(sub, progress_help: str) -> None:
    """`warp-sph list`."""
    q = sub.add_parser("list", help="registered operators, Laplacians, kernels, schemes and cases (compact); "
                       "`list NAME` shows one in full, a case with every parameter it takes")
    q.add_argument("name", nargs="*", metavar="NAME", help="a case, scheme, operator, Laplacian or kernel")
    q.add_argument("--all", action="store_true", help="every scheme and case with all its parameters")
    q.add_argument("--json", action="store_true", help="machine-readable output on stdout")
    q.set_defaults(func=cmd_list)


def run_case_help(argv: list) -> str | None:
    """The case's parameters for `warp-sph run CASE --help` (None where argv is not that or the case is unknown:
    argparse's help stands alone)."""
    if len(argv) < 3 or argv[0] != "run" or not ({"-h", "--help"} & set(argv)):
        return None
    case = argv[1]
    try:
        return case_text(_case(case)) if case in case_names() else None
    except InputError:
        return None
