"""A picture of one run (``warp-sph plot RUN.h5``, :func:`plot_run`): the particles coloured by a field at chosen
snapshots, one panel each, one colour bar (2-D: x-y; 1-D: the field against x, overlaid; 3-D: a slice one dx thick),
the walls in grey; a second figure of the diagnostics against t, the named errors, the status and a failure (red);
a GIF, one frame per snapshot. matplotlib (the `plot` extra) is imported only when asked, its Agg canvas only."""

from __future__ import annotations

import math
import os

import numpy as np

from ..base.errors import InputError, unknown_name
from ..io.atomic import CHECKPOINT_LAYOUTS, RUN_LAYOUTS, check_writable, h5_attr, open_h5
from ..io.runfile import read_result
from ..io.units import unit_label

#: the default colouring field, the first of these present; else the first scalar field not in BOOKKEEPING
PREFERRED = ("pressure", "depth", "density", "surface")
BOOKKEEPING = ("mass", "smoothing_length", "weight", "bed")
#: diagnostics drawn as their relative drift (v - v0) / |v0|
CONSERVED = ("mass",)
#: the most particle panels of one figure (more: choose fewer snapshots, or --animate)
MAX_PANELS = 24
PANEL_IN = 3.6
CMAP = "viridis"
FORMATS = ("png", "pdf", "svg", "jpg", "jpeg", "webp", "tif", "tiff", "eps", "ps")


def _mpl():
    """matplotlib's Figure and Agg canvas, imported on demand."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        raise InputError("plotting needs matplotlib: pip install 'warp-sph[plot]'") from None

    def new(**kw):
        fig = Figure(layout="constrained", **kw)
        FigureCanvasAgg(fig)
        return fig
    return new


def load_run(path: str):
    """The run file at `path` as a RunResult; a checkpoint, study or stability map refused, saying what it is."""
    path = os.fspath(path)
    with open_h5(path, "run file") as f:
        layout = str(h5_attr(f.attrs.get("layout", "")))
    if layout not in RUN_LAYOUTS:
        if layout in CHECKPOINT_LAYOUTS:
            what = ("a checkpoint (the state to restart from, no time series): plot the run file of that run, or "
                    f"continue it into one with `warp-sph run CASE --restart {path} --output RUN.h5`")
        elif layout.startswith("warp-sph study"):
            what = "a study table: its figure is `warp-sph study ... --plot FIG.png`"
        elif layout.startswith("warp-sph stability"):
            what = "a stability map: its figure is `warp-sph stability ... --plot FIG.png`"
        else:
            what = f"not a warp-sph file (layout {layout!r})"
        raise InputError(f"{path} is {what}; `warp-sph plot` draws run files (`warp-sph run CASE --output RUN.h5`); "
                         f"`warp-sph info {path}` says what the file holds")
    return read_result(path)


def frames(res) -> list:
    """[(time, step, fields)] of the run: its snapshots, or its final fields where it took none."""
    if res.snapshots:
        return list(res.snapshots)
    if res.fields:
        return [(res.time, res.steps, res.fields)]
    raise InputError(f"nothing to plot: the run file of {res.case} holds neither snapshots nor final fields "
                     f"(status {res.status})")


def choose_field(fields: dict, name: str | None = None) -> str:
    """The field to colour by: `name` (refused, naming the available ones, if the run has no such field) or the
    default (PREFERRED, then the first scalar field not in BOOKKEEPING, then the first field)."""
    available = sorted(k for k in fields if k != "x")
    if name is not None:
        if name not in available:
            raise unknown_name("field", name, available)
        return name
    if not available:
        raise InputError("nothing to plot: the run file holds positions only")
    scalars = [k for k in available if np.ndim(fields[k]) == 1]
    for k in (*[p for p in PREFERRED if p in scalars], *[k for k in scalars if k not in BOOKKEEPING], *available):
        return k


def values(fields: dict, name: str) -> np.ndarray:
    """A field as one number per particle: a vector field's magnitude."""
    a = np.asarray(fields[name], dtype=np.float64)
    return np.linalg.norm(a, axis=1) if a.ndim == 2 else a


def _parse_list(spec, kind, what: str) -> list:
    if isinstance(spec, str):
        try:
            return [kind(s) for s in spec.split(",") if s.strip()]
        except ValueError:
            raise InputError(f"{what} expects a comma-separated list, got {spec!r}") from None
    return [kind(s) for s in (spec if np.iterable(spec) else [spec])]


def select(times_of: list, snapshots=None, times=None) -> list:
    """Indices into the run's frames: `snapshots` ("all", "0,-1", a list of indices, negatives from the end),
    `times` (the nearest frame to each), or by default the first, middle and last. Duplicates dropped."""
    n = len(times_of)
    if snapshots is not None and times is not None:
        raise InputError("give --snapshots or --times, not both")
    if isinstance(snapshots, str) and snapshots.strip().lower() == "all":
        picked = list(range(n))
    elif snapshots is not None:
        picked = []
        for i in _parse_list(snapshots, int, "--snapshots"):
            if not -n <= i < n:
                raise InputError(f"snapshot {i} is out of range: the run has {n} snapshot{'s' * (n != 1)} "
                                 f"(0 to {n - 1}, or -1 for the last)")
            picked.append(i % n)
    elif times is not None:
        t = np.asarray(times_of)
        picked = [int(np.argmin(np.abs(t - v))) for v in _parse_list(times, float, "--times")]
    else:
        picked = [0, (n - 1) // 2, n - 1]
    picked = list(dict.fromkeys(picked))
    if not 0 < len(picked) <= MAX_PANELS:
        raise InputError(f"{len(picked)} snapshots asked: a figure holds 1 to {MAX_PANELS} panels; choose them "
                         f"(--snapshots 0,10,-1 or --times ...), or write them all as an animation (--animate RUN.gif)")
    return picked


def view(x: np.ndarray, dx: float, z_mid: float | None = None):
    """(mask of the particles shown, the plane's words) of positions `x`: all in 1-D and 2-D; in 3-D the slice one
    dx thick, |z - z_mid| < dx / 2 (z_mid: the particle layer nearest the middle), or where it is empty all of
    them projected on x-y."""
    x = np.asarray(x)
    if x.ndim < 2 or x.shape[1] < 3:
        return np.ones(len(x), dtype=bool), ""
    zm = mid_layer(x) if z_mid is None else z_mid
    keep = np.abs(x[:, 2] - zm) < 0.5 * dx
    if not keep.any():
        return np.ones(len(x), dtype=bool), "projection on x-y"
    return keep, f"slice |z - {zm:.3g}| < {0.5 * dx:.3g}"


def mid_layer(x: np.ndarray) -> float:
    z = np.asarray(x)[:, 2]
    return float(z[np.argmin(np.abs(z - 0.5 * (z.min() + z.max())))])


def _status_line(res) -> str:
    line = f"{res.case} [{res.scheme}]: {res.status}, {res.steps} steps to t = {res.time:.4g}, {res.particles} " \
           "particles"
    f = res.failure
    return line + (f"\nFAILED at step {f.get('step')}, t = {float(f.get('time', math.nan)):.4g}: {f.get('reason')} "
                   f"in {f.get('field')} of particle {f.get('particle')}" if f else "")


class Scene:
    """What every particle panel and animation frame of one run shares: the frames, the field, the colour range,
    the axis limits, the walls and, in 3-D, the slice."""

    def __init__(self, res, field: str | None = None):
        self.res, self.frames = res, frames(res)
        self.field = choose_field(self.frames[0][2], field)
        self.label = (f"|{self.field}|" if np.ndim(self.frames[0][2][self.field]) == 2 else self.field) + \
            (" " + unit_label(res.units, self.field)).rstrip()
        x0 = np.asarray(self.frames[0][2]["x"])
        self.dim = 1 if x0.ndim == 1 else x0.shape[1]
        h = self.frames[0][2].get("smoothing_length", [1.3])  # dx: the run's, else h / h_factor
        self.dx = float(res.params.get("dx") or np.median(h) / float(res.params.get("h_factor") or 1.3))
        self.z_mid = mid_layer(x0) if self.dim == 3 else None
        v = np.concatenate([values(f, self.field) for _, _, f in self.frames])
        v = v[np.isfinite(v)]
        self.vmin, self.vmax = (float(v.min()), float(v.max())) if len(v) else (0.0, 1.0)
        walls = np.asarray(res.walls.get("x", np.zeros((0, max(self.dim, 1)))))
        self.walls = walls[view(walls, self.dx, self.z_mid)[0]] if len(walls) and self.dim >= 2 else None
        pts = [np.asarray(f["x"]) for _, _, f in self.frames] + ([self.walls] if self.walls is not None else [])
        allx = np.concatenate([p.reshape(len(p), -1) for p in pts])
        lo, hi = np.nanmin(allx, axis=0), np.nanmax(allx, axis=0)
        pad = 0.5 * self.dx
        self.xlim = (lo[0] - pad, hi[0] + pad)
        vpad = 0.05 * ((self.vmax - self.vmin) or abs(self.vmax) or 1.0)  # 1-D: the field's range
        self.ylim = (lo[1] - pad, hi[1] + pad) if self.dim >= 2 else (self.vmin - vpad, self.vmax + vpad)

    def panel_size(self) -> tuple:
        if self.dim == 1:
            return 2 * PANEL_IN, 0.6 * PANEL_IN
        aspect = (self.ylim[1] - self.ylim[0]) / max(self.xlim[1] - self.xlim[0], 1e-300)
        return PANEL_IN, min(max(PANEL_IN * aspect, 0.4 * PANEL_IN), 2 * PANEL_IN)

    def marker_area(self, width_in: float) -> float:
        """Points squared of a marker about one dx across in a panel `width_in` inches wide."""
        per_unit = 72.0 * width_in / max(self.xlim[1] - self.xlim[0], 1e-300)
        return float(np.clip((0.9 * self.dx * per_unit) ** 2, 0.3, 200.0))

    def shown(self, k: int):
        """(positions on the page, the values, the plane's words) of frame `k`."""
        f = self.frames[k][2]
        x, v = np.asarray(f["x"]), values(f, self.field)
        if self.dim == 1:
            order = np.argsort(x, kind="stable")
            return x[order], v[order], ""
        keep, plane = view(x, self.dx, self.z_mid)
        return x[keep][:, :2], v[keep], plane

    def title(self, k: int) -> str:
        return "t = {:.4g} (step {})".format(*self.frames[k][:2])

    def draw(self, ax, k: int, width_in: float):
        """Frame `k` in `ax`: the walls in grey, then the particles coloured by the field (2-D, 3-D), or the field
        against x (1-D). Returns the artist of the particles."""
        xy, v, plane = self.shown(k)
        ax.set_xlim(*self.xlim)
        ax.set_ylim(*self.ylim)
        if self.dim == 1:
            ax.set(xlabel="x", ylabel=self.label)
            return ax.plot(xy, v, ".-", ms=3, lw=1)[0]
        s = self.marker_area(width_in)
        if self.walls is not None and len(self.walls):
            ax.scatter(self.walls[:, 0], self.walls[:, 1], s=s, c="0.6", marker="s", linewidths=0, label="walls")
        sc = ax.scatter(xy[:, 0], xy[:, 1], c=v, s=s, cmap=CMAP, vmin=self.vmin, vmax=self.vmax, linewidths=0)
        ax.set_aspect("equal")
        ax.set(xlabel="x", ylabel="y")
        ax.set_title(self.title(k) + (f"\n{plane}" if plane else ""), fontsize=9)
        return sc


def particles_figure(res, field: str | None = None, chosen=None):
    """The particle figure of a RunResult at frame indices `chosen` (default: first, middle, last) without saving
    it: one panel per frame (labelled "snapshot K"; 1-D: one panel, a curve per frame labelled with its time)."""
    new = _mpl()
    import matplotlib

    sc = Scene(res, field)
    chosen = select([t for t, _, _ in sc.frames]) if chosen is None else list(chosen)
    w, h = sc.panel_size()
    if sc.dim == 1:
        fig = new(figsize=(w + 0.5, h + 0.9))
        ax = fig.add_subplot()
        ax.set_label("snapshot " + ",".join(map(str, chosen)))
        cmap = matplotlib.colormaps[CMAP]
        for i, k in enumerate(chosen):
            sc.draw(ax, k, w).set(color=cmap(0.9 * i / max(len(chosen) - 1, 1)), label=sc.title(k))
        ax.legend(fontsize=7, ncols=math.ceil(len(chosen) / 8))
        ax.grid(True, alpha=0.3)
    else:
        ncols = min(len(chosen), 4)
        nrows = math.ceil(len(chosen) / ncols)
        fig = new(figsize=(ncols * w + 1.0, nrows * h + 0.9))
        axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
        for ax, k in zip(axes, chosen):
            ax.set_label(f"snapshot {k}")
            art = sc.draw(ax, k, w)
        for ax in axes[len(chosen):]:
            ax.set_axis_off()
        fig.colorbar(art, ax=list(axes), label=sc.label, shrink=0.9)
    fig.suptitle(_status_line(res) + f"\ncoloured by {sc.label}" * (sc.dim > 1), fontsize=10,
                 color="red" if res.failure else "black")
    return fig


def _series(res) -> tuple:
    """([(name, t, values, ylabel)] of the diagnostics to draw, the names of those zero or not finite throughout):
    every series as long as t; conserved ones (CONSERVED) as their relative drift."""
    d = res.diagnostics
    t = np.asarray(d.get("t", []), dtype=np.float64)
    out, flat = [], []
    for name in sorted(set(d) - {"t", "step"}):
        v = np.asarray(d[name], dtype=np.float64)
        if v.ndim != 1 or len(v) != len(t) or not len(t):
            continue
        if name in CONSERVED and v[0] != 0 and np.isfinite(v[0]):
            out.append((name, t, (v - v[0]) / abs(v[0]), f"({name} - {name}0) / {name}0"))
        elif not np.isfinite(v).any() or not np.any(v):
            flat.append(f"{name} ({'zero' if np.isfinite(v).all() else 'not finite'})")
        else:
            out.append((name, t, v, unit_label(res.units, name)))
    return out, flat


def _summary_text(res, flat: list) -> list:
    """[(text, colour)] lines of the diagnostics figure's text row: the status, the operators, the errors, the
    series not drawn, a failure."""
    lines = [(_status_line(res).split("\n")[0], "red" if res.failure else "black")]
    lines += [(f"operators: {', '.join(f'{k} = {v}' for k, v in res.operators.items())}", "black")] * bool(
        res.operators)
    lines += [(f"errors: {', '.join(f'{k} = {v:.4g}' for k, v in sorted(res.errors.items()))}", "black")
              if res.errors else ("errors: none recorded", "0.4")]
    lines += [(f"not drawn, zero or not finite throughout: {', '.join(flat)}", "0.4")] * bool(flat)
    f = res.failure or {}
    lines += [(f"FAILED: {k} = {f[k]:.6g}" if isinstance(f[k], float) else f"FAILED: {k} = {f[k]}", "red")
              for k in ("step", "time", "particle", "field", "value", "reason", "last_good_time") if k in f]
    return lines


def diagnostics_figure(res):
    """The diagnostics of a RunResult against t, one panel each (a failure's time as a red dashed line), and a
    text row below: the status, the operators, the named errors and a failure (red); without saving it."""
    new = _mpl()
    series, flat = _series(res)
    lines = _summary_text(res, flat) + [("no diagnostics recorded", "0.4")] * (not series)
    ncols = max(min(len(series), 4), 2)
    nrows = math.ceil(len(series) / ncols)
    text_h = 0.16 * len(lines) + 0.2
    fig = new(figsize=(3.3 * ncols, 2.4 * nrows + text_h + 0.4))
    grid = fig.add_gridspec(nrows + 1, ncols, height_ratios=[2.4] * nrows + [text_h])
    t_fail = float(res.failure["time"]) if res.failure and "time" in res.failure else None
    for i, (name, t, v, ylabel) in enumerate(series):
        ax = fig.add_subplot(grid[i // ncols, i % ncols], label=f"diagnostic {name}")
        ax.plot(t, v, "-", lw=1.2)
        pos = v[np.isfinite(v)]
        if name == "dt" and pos.min() > 0 and pos.max() > 20 * pos.min():
            ax.set_yscale("log")
        if t_fail is not None:
            ax.axvline(t_fail, color="red", ls="--", lw=1)
        ax.set_title(name, fontsize=9)
        ax.set(xlabel=f"t {unit_label(res.units, 't')}".rstrip(), ylabel=ylabel)
        ax.grid(True, alpha=0.3)
        ax.tick_params(labelsize=7)
    text = fig.add_subplot(grid[nrows, :], label="summary")
    text.set_axis_off()
    for i, (s, c) in enumerate(lines):
        text.annotate(s, (0.0, 1.0), xycoords="axes fraction", xytext=(0, -11 * i), textcoords="offset points",
                      color=c, fontsize=7.5, va="top", family="monospace").set_in_layout(False)
    fig.suptitle(f"{res.case}: diagnostics" + " (FAILED)" * bool(res.failure), fontsize=10,
                 color="red" if res.failure else "black")
    return fig


def write_gif(res, path: str, field: str | None = None, fps: float = 5.0) -> str:
    """A GIF of the run at `path`, one frame per snapshot (matplotlib's PillowWriter)."""
    new = _mpl()
    from matplotlib.animation import FuncAnimation, PillowWriter

    sc = Scene(res, field)
    w, h = sc.panel_size()
    fig = new(figsize=(w + (1.2 if sc.dim > 1 else 0.3), h + 0.9))
    ax = fig.add_subplot()
    art = sc.draw(ax, 0, w)
    _ = fig.colorbar(art, ax=ax, label=sc.label) if sc.dim > 1 else ax.grid(True, alpha=0.3)
    fig.suptitle(f"{res.case} [{res.scheme}]" + (f" ({res.status})" if res.failure else ""), fontsize=9,
                 color="red" if res.failure else "black")

    def update(k):
        xy, v, plane = sc.shown(k)
        if sc.dim == 1:
            art.set_data(xy, v)
        else:
            art.set_offsets(xy)
            art.set_array(v)
        ax.set_title(sc.title(k) + (f"\n{plane}" if plane else ""), fontsize=9)
        return (art,)

    anim = FuncAnimation(fig, update, frames=len(sc.frames), blit=False)
    anim.save(path, writer=PillowWriter(fps=fps), dpi=80)
    return path


def outputs(path: str, out: str | None = None, animate_to: str | None = None) -> tuple:
    """(figure, diagnostics figure, GIF or None) paths: `out` or <run file without .h5>.png, and
    <figure without its suffix>-diagnostics.<suffix> beside it; each refused where it cannot be written."""
    stem = os.path.splitext(os.fspath(path).removesuffix(".partial"))[0]  # a working file: as its run file
    out = os.fspath(out) if out else stem + ".png"
    base, ext = os.path.splitext(out)
    if ext.lower().lstrip(".") not in FORMATS:
        raise InputError(f"cannot write the figure {out}: its suffix names no image format; use "
                         f"{', '.join('.' + e for e in FORMATS)} (e.g. --out RUN.png)")
    diag = f"{base}-diagnostics{ext}"
    gif = os.fspath(animate_to) if animate_to else None
    if gif and not gif.lower().endswith(".gif"):
        raise InputError(f"--animate writes a GIF: give a file ending in .gif, got {gif}")
    for p in (out, diag, gif):
        if p:
            check_writable(p)
    if os.path.abspath(out) == os.path.abspath(path) or (gif and os.path.abspath(gif) == os.path.abspath(path)):
        raise InputError(f"the figure would replace the run file {path}: choose another --out / --animate")
    return out, diag, gif


def plot_run(path: str, out: str | None = None, field: str | None = None, snapshots=None, times=None,
             animate: str | None = None) -> list:
    """A picture of the run file `path`: the particles coloured by `field` (default: pressure, else depth, else
    the first scalar field; a vector's magnitude) at `snapshots` ("all", "0,-1", indices) or the snapshots nearest
    `times` (default: first, middle, last), written to `out` (default <run file without .h5>.png); its diagnostics,
    errors and status to <out without suffix>-diagnostics.png; with `animate`, a GIF of every snapshot.
    Returns the paths written. Bad input (not a run file, an unknown field, a folder that does not exist) raises
    InputError before anything is drawn."""
    res = load_run(path)
    fig_path, diag_path, gif = outputs(path, out, animate)
    fr = frames(res)
    name = choose_field(fr[0][2], field)
    chosen = select([t for t, _, _ in fr], snapshots, times)
    particles_figure(res, name, chosen).savefig(fig_path, dpi=130)
    diagnostics_figure(res).savefig(diag_path, dpi=110)
    written = [fig_path, diag_path]
    if gif:
        written.append(write_gif(res, gif, name))
    return written
