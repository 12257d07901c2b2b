"""`warp-sph validate`: the validation matrix (warp_sph/tools/validate.py)."""

from __future__ import annotations

import os
import sys

from ..base.errors import InputError
from ..ops.spec import operator_info
from ..tools import refinement
from ..tools.rows import device_name
from ..tools.validate import PAGE, page, validate, write
from .common import print_json


def _emit(args, res: dict, cmd: str, card: str, write_page, page_text) -> None:
    """What validate and refine do with their result: --write the page (and its data) under ROOT, --json on stdout,
    else the page on stdout."""
    res["device_name"] = card
    if args.write:
        root = args.write if isinstance(args.write, str) else os.getcwd()
        for p in write_page(res, root, cmd, card):
            sys.stderr.write(f"wrote {p}\n")
    if args.json:
        print_json(res)
    elif not args.write:
        sys.stdout.write(page_text(res, cmd, card))


def cmd_validate(args) -> int:
    mode = "full" if args.full else "quick"
    if args.write and args.cases:
        raise InputError("--write writes the whole matrix's page: drop --cases (or print a part without --write)")
    say = (lambda m: sys.stderr.write(m + "\n")) if args.progress else None
    res = validate(mode, cases=args.cases or None, device=args.device, progress=say)
    cmd = "warp-sph validate " + ("--full" if args.full else "--quick") + (" --device " + args.device
                                                                           if args.device else "") + " --write"
    _emit(args, res, cmd, device_name(args.device), write, page)
    return 0 if all(r["passed"] for r in res["rows"]) else 1


def add_validate_parser(sub, progress_help: str) -> None:
    """`warp-sph validate`."""
    v = sub.add_parser("validate", help="the validation matrix: every case with its scheme's defaults at three or "
                       "more resolutions, its primary error against its declared tolerance (exit 1 if a row fails)")
    mode = v.add_mutually_exclusive_group()
    mode.add_argument("--quick", action="store_true", help="the 1-D and 2-D cases at their quick resolutions "
                      "(the default; minutes on a CPU)")
    mode.add_argument("--full", action="store_true", help="every case at its full resolutions, the 3-D ones "
                      "included (a GPU: --device cuda)")
    v.add_argument("--cases", nargs="+", default=None, metavar="CASE", help="only these cases")
    v.add_argument("--device", default=None, help="Warp device of every run (default: the runs' default)")
    v.add_argument("--write", nargs="?", const=True, default=None, metavar="ROOT", help=f"write {PAGE}, its JSON "
                   "and its figure under ROOT (default: the current folder, the repository's root)")
    v.add_argument("--json", action="store_true", help="the matrix as JSON on stdout")
    v.add_argument("--progress", action="store_true", help="a line per run on stderr")
    v.set_defaults(func=cmd_validate)


def cmd_refine(args) -> int:
    for op in args.operators:
        operator_info(op)
    mode = "quick" if args.quick else ("large" if args.large else "full")
    if args.write and (args.quick or args.operators != list(refinement.OPERATORS)):
        raise InputError("--write writes the full (or large) tables' page: drop --quick and --operators")
    say = (lambda m: sys.stderr.write(m + "\n")) if args.progress else None
    res = refinement.refine(mode, operators=args.operators, device=args.device, progress=say)
    cmd = "warp-sph refine" + (" --large" if args.large else "") + (" --device " + args.device if args.device
                                                                      else "") + " --write"
    _emit(args, res, cmd, device_name(args.device), refinement.write, refinement.page)
    return 0


def add_refine_parser(sub, progress_help: str) -> None:
    """`warp-sph refine`."""
    v = sub.add_parser("refine", help="refinement tables of gradient operators on jittered periodic sets with "
                       "constant, smooth and white-noise h, 1-, 2- and 3-D: error, weak error, orders, cost")
    size = v.add_mutually_exclusive_group()
    size.add_argument("--quick", action="store_true", help="1-D only (seconds; what the test suite checks)")
    size.add_argument("--large", action="store_true", help="one more resolution per dimension (2-D 80^2, 3-D 24^3, "
                      "1-D 512: a GPU, --device cuda)")
    v.add_argument("--operators", nargs="+", default=list(refinement.OPERATORS), metavar="OP",
                   help=f"the operators (default: {' '.join(refinement.OPERATORS)})")
    v.add_argument("--device", default=None, help="Warp device (default: cpu)")
    v.add_argument("--write", nargs="?", const=True, default=None, metavar="ROOT",
                   help=f"write {refinement.PAGE} and its JSON under ROOT (default: the current folder, the "
                   "repository's root)")
    v.add_argument("--json", action="store_true", help="the tables as JSON on stdout")
    v.add_argument("--progress", action="store_true", help="a line per operator and set on stderr")
    v.set_defaults(func=cmd_refine)
