"""The `warp-sph` command line (also `python -m warp_sph`).

Exit codes: 0 success, 1 numerical failure (a run that blew up, a declared property that does not hold),
2 bad input (refused before anything is compiled), 130 interrupted (Ctrl-C; a final checkpoint is written where
checkpointing is on). ``--json`` output is strict JSON: NaN and infinities are null.
"""

from __future__ import annotations

import argparse
import os
import sys
import warnings

from .._version import __version__
from ..base.config import init
from ..base.errors import InputError, RestartWarning, RunInterrupted
from .common import show_warning
from .export import add_export_parser
from .listing import add_list_parser, run_case_help
from .plotting import add_plot_parser
from .run import add_docs_parser, add_info_parser, add_run_parser, add_verify_parser
from .studies import add_stability_parser, add_study_parser
from .validating import add_refine_parser, add_validate_parser


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="warp-sph", description="SPH gradient operators on NVIDIA Warp: list the "
                                "registered plugins, verify their declared properties, run cases, compare operators "
                                "(error against run time, stability maps), inspect result files. Exit codes: 0 ok, "
                                "1 numerical failure, 2 bad input, 130 interrupted.")
    p.add_argument("--version", action="version", version=f"warp-sph {__version__}",
                   help="print the version and exit")
    sub = p.add_subparsers(dest="command", required=True)
    progress_help = ("--progress forces the progress line on stderr (elapsed time, %% done, ETA), --no-progress "
                     "turns it off (default: on when stderr is a terminal and --json is not given)")

    for add in (add_list_parser, add_verify_parser, add_run_parser, add_info_parser, add_export_parser,
                add_plot_parser, add_study_parser, add_stability_parser, add_validate_parser, add_refine_parser,
                add_docs_parser):
        add(sub, progress_help)
    return p


def _requested_device(args) -> str | None:
    dev = getattr(args, "device", None)
    for item in getattr(args, "set", None) or []:
        if item.replace("-", "_").startswith("device="):
            dev = item.split("=", 1)[1]
    return dev


def main(argv=None) -> int:
    parser = build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help: `run CASE --help` adds the case's parameters to argparse's help
        if exc.code == 0:
            extra = run_case_help(argv)
            if extra:
                print("\n" + extra)
        raise
    try:
        with warnings.catch_warnings():
            warnings.showwarning = show_warning
            warnings.simplefilter("always", RestartWarning)
            init(_requested_device(args))  # quiet about a missing CUDA driver unless CUDA is asked for
            return args.func(args)
    except InputError as exc:
        print(f"warp-sph: error: {exc}", file=sys.stderr)
        return 2
    except RunInterrupted as exc:
        print(f"warp-sph: {exc.message()}", file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print("warp-sph: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader of stdout went away (`warp-sph list | head`): not an error of the run
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
