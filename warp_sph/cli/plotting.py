"""`warp-sph plot`: a picture of one run file."""

from __future__ import annotations

from ..tools.runplot import MAX_PANELS, plot_run
from .common import print_json


def cmd_plot(args) -> int:
    written = plot_run(args.file, out=args.out, field=args.field, snapshots=args.snapshots, times=args.times,
                       animate=args.animate)
    if args.json:
        print_json({"file": args.file, "written": written})
    else:
        for p in written:
            print(p)
    return 0


def add_plot_parser(sub, progress_help: str) -> None:
    """`warp-sph plot`."""
    p = sub.add_parser("plot", help="a picture of a run file: the particles coloured by a field at chosen "
                       "snapshots (walls in grey), the diagnostics against time with the errors and the status, "
                       "optionally a GIF of every snapshot; prints the files written (needs matplotlib: "
                       "pip install 'warp-sph[plot]')",
                       description="Draw a run file (warp-sph run CASE --output RUN.h5). Writes FIG (default "
                       "RUN.png): one panel per chosen snapshot, the time in each title, one colour bar (2-D: x "
                       "against y; 1-D: the field against x, the snapshots overlaid; 3-D: the slice one dx thick "
                       "through the particle layer nearest mid-height in z, said in the title), and beside it "
                       "FIG-diagnostics.png (same suffix as FIG): each diagnostic time series against t (mass as "
                       "its relative drift), the operators, the case's named errors and the status; a failed run's "
                       "failure (step, time, particle, field, reason) in red. Existing figures are replaced "
                       "(they are derived from the run file). Exit 2 on bad input: not a run file (a checkpoint, "
                       "a study), an unknown field, a folder that does not exist.")
    p.add_argument("file", metavar="RUN.h5", help="a run file (or the .partial working file of a run still going)")
    p.add_argument("--out", default=None, metavar="FIG.png", help="the particle figure (default: the run file "
                   "with .png for .h5; .pdf, .svg, ... also); the diagnostics go to FIG-diagnostics.png beside it")
    p.add_argument("--field", default=None, help="the field to colour by (default: pressure, else depth, else "
                   "density, else the first scalar field; a vector field shows its magnitude); an unknown name "
                   "is refused with the run's fields")
    p.add_argument("--snapshots", default=None, metavar="K,K,...|all", help="snapshot indices, 0 the first, -1 "
                   f"the last, or all (at most {MAX_PANELS} panels; a list that starts with a minus takes '=': "
                   "--snapshots=-2,-1); default: first, middle and last (a run without snapshots: its final fields)")
    p.add_argument("--times", default=None, metavar="T,T,...", help="instead of --snapshots: the snapshot "
                   "nearest each of these times")
    p.add_argument("--animate", default=None, metavar="OUT.gif", help="also write a GIF, one frame per snapshot "
                   "(same field, colour range of the whole run)")
    p.add_argument("--json", action="store_true", help="the files written as JSON on stdout")
    p.set_defaults(func=cmd_plot)
