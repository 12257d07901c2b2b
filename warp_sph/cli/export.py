"""`warp-sph export`: the files beside a run file, (re)written from it: H5MD, XDMF or VTU."""

from __future__ import annotations

import os

from ..base.errors import InputError
from ..io.atomic import RUN_LAYOUTS, check_writable, h5_attr, h5md_path, open_h5
from ..io.h5md import write_h5md
from ..io.viewers import write_vtu, write_xdmf


def _check_run_file(path: str) -> None:
    f = open_h5(path, "run file")
    with f:
        layout = str(h5_attr(f.attrs.get("layout", "")))
        if layout not in RUN_LAYOUTS:
            raise InputError(f"{path} is not a warp-sph run file (layout {layout!r}): `warp-sph info {path}` says "
                             f"what it is; export reads the --output file of `warp-sph run`")
        if "final" not in f:
            raise InputError(f"{path} is the file of a run that has not finished: restart that run from its "
                             f"checkpoint to finish it, then export")


def cmd_export(args) -> int:
    _check_run_file(args.file)
    if args.format != "h5md" and args.out:
        raise InputError(f"--out is for --format h5md; the {args.format} files are written beside the run file "
                         f"(their names follow it)")
    if args.format == "h5md":
        out = args.out or h5md_path(args.file)
        check_writable(out)
        if os.path.exists(out) and not args.overwrite:
            raise InputError(f"{out} exists: pass --overwrite to replace it, or --out another file")
        written = write_h5md(args.file, out)
    else:
        written = (write_xdmf if args.format == "xdmf" else write_vtu)(args.file)
    print(written)
    return 0


def add_export_parser(sub, progress_help: str) -> None:
    """`warp-sph export`."""
    e = sub.add_parser("export", help="write the files beside a run file from it: its trajectory in the H5MD layout "
                       "(the HDF5 standard for particle data, read by MDAnalysis and h5md tools), the XDMF index "
                       "(ParaView) or the VTU series")
    e.add_argument("file", help="a run file (the --output of `warp-sph run`)")
    e.add_argument("--format", choices=["h5md", "xdmf", "vtu"], default="h5md", help="what to write (default h5md: "
                   "<run>.h5md; xdmf: <run>.xdmf; vtu: <run>_NNNNNN.vtu files and <run>.pvd)")
    e.add_argument("--out", default=None, metavar="FILE.h5md", help="the H5MD file (default: beside the run file)")
    e.add_argument("--overwrite", action="store_true", help="replace an existing H5MD file")
    e.set_defaults(func=cmd_export)
