"""`warp-sph plot RUN.h5` / warp_sph.plot_run (issue 40, item 9): a picture of one run file. The runs are made once
per module (a 2-D dam break with walls, a 1-D Stoker run that fails, a 3-D Taylor-Green run, a checkpoint)."""

import sys

import h5py
import numpy as np
import pytest

import warp_sph
from warp_sph import InputError, cli
from warp_sph.tools import runplot

matplotlib = pytest.importorskip("matplotlib")


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("plot_run")
    out = {"dir": d}
    out["db"] = str(d / "db.h5")
    warp_sph.simulate("dam_break", dx=0.1, t_end=0.1, output=out["db"], output_interval=0.025)
    out["boom"] = str(d / "boom.h5")  # negative depth at step 12 (as in test_io), snapshots up to t = 0.25
    r = warp_sph.simulate("stoker", dx=0.06, cfl=4.0, order=1, output=out["boom"], diag_every=5,
                          output_interval=0.05)
    assert r.status == "failed"
    out["tg3"] = str(d / "tg3.h5")
    warp_sph.simulate("taylor_green_3d", dx=2 * np.pi / 8, t_end=0.1, output=out["tg3"], output_interval=0.05)
    out["ck"] = str(d / "ck.h5")
    warp_sph.simulate("stoker", dx=0.1, checkpoint=out["ck"], max_steps=5)
    return out


def _panels(fig):
    return {ax.get_label(): ax for ax in fig.axes if ax.get_label().startswith("snapshot")}


def _particles(ax):
    """The scatter of the particles (coloured by an array) and that of the walls (one grey) of a panel."""
    coloured = [c for c in ax.collections if c.get_array() is not None]
    grey = [c for c in ax.collections if c.get_array() is None]
    assert len(coloured) == 1
    return coloured[0], grey


def test_cli_writes_the_figures_and_the_animation(runs, capsys):
    db = runs["db"]
    gif = str(runs["dir"] / "db.gif")
    assert cli.main(["plot", db, "--animate", gif]) == 0
    png, diag = db[:-3] + ".png", db[:-3] + "-diagnostics.png"
    assert capsys.readouterr().out.split() == [png, diag, gif]
    for p in (png, diag):
        with open(p, "rb") as fh:
            assert fh.read(8) == b"\x89PNG\r\n\x1a\n"
        img = matplotlib.image.imread(p)
        assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 400 and img.shape[2] in (3, 4)
    from PIL import Image

    n = len(warp_sph.read_result(db).snapshots)
    assert n == 5
    with Image.open(gif) as im:
        assert im.format == "GIF" and im.n_frames == n


def test_the_colours_are_the_stored_field(runs):
    res = runplot.load_run(runs["db"])
    assert runplot.Scene(res).field == "pressure"  # the default where there is a pressure
    fig = runplot.particles_figure(res, None, [0, 2, 4])
    panels = _panels(fig)
    assert sorted(panels) == ["snapshot 0", "snapshot 2", "snapshot 4"]
    for k in (0, 2, 4):
        t, _, fields = res.snapshots[k]
        ax = panels[f"snapshot {k}"]
        fluid, walls = _particles(ax)
        assert np.array_equal(np.asarray(fluid.get_array()), fields["pressure"])
        assert np.array_equal(fluid.get_offsets(), fields["x"])
        assert len(walls) == 1 and np.array_equal(walls[0].get_offsets(), res.walls["x"])  # walls in grey
        assert f"t = {t:.4g}" in ax.get_title()
    # one colour bar for all panels, over the whole run's range
    assert len(fig.axes) == 4
    allp = np.concatenate([f["pressure"] for _, _, f in res.snapshots])
    assert fluid.norm.vmin == allp.min() and fluid.norm.vmax == allp.max()
    # a vector field shows its magnitude
    fig = runplot.particles_figure(res, "velocity", [3])
    fluid, _ = _particles(_panels(fig)["snapshot 3"])
    assert np.allclose(fluid.get_array(), np.linalg.norm(res.snapshots[3][2]["velocity"], axis=1))
    assert "|velocity|" in fig.get_suptitle()


def test_a_failed_1d_run_shows_its_failure(runs):
    written = warp_sph.plot_run(runs["boom"], out=str(runs["dir"] / "boom.pdf"), times="0,0.1,9")
    assert written == [str(runs["dir"] / "boom.pdf"), str(runs["dir"] / "boom-diagnostics.pdf")]
    res = runplot.load_run(runs["boom"])
    assert runplot.select([t for t, _, _ in res.snapshots], times="0,0.1,9") == [0, 2, len(res.snapshots) - 1]
    fig = runplot.particles_figure(res, None, [0, len(res.snapshots) - 1])
    (ax,) = _panels(fig).values()
    assert runplot.Scene(res).field == "depth"  # shallow water: no pressure
    for line, k in zip(ax.lines, (0, len(res.snapshots) - 1)):
        x, h = res.snapshots[k][2]["x"], res.snapshots[k][2]["depth"]
        order = np.argsort(x, kind="stable")
        assert np.array_equal(line.get_xdata(), x[order]) and np.array_equal(line.get_ydata(), h[order])
    assert "FAILED at step 12" in fig.get_suptitle() and "negative depth" in fig.get_suptitle()
    diag = runplot.diagnostics_figure(res)
    texts = [t for ax in diag.axes if ax.get_label() == "summary" for t in ax.texts]
    red = " ".join(t.get_text() for t in texts if t.get_color() == "red")
    assert "failed" in red and "reason = negative depth" in red and "particle = 107" in red
    names = {ax.get_label() for ax in diag.axes}
    assert {"diagnostic dt", "diagnostic mass", "diagnostic max_velocity"} <= names
    mass = next(ax for ax in diag.axes if ax.get_label() == "diagnostic mass").lines[0].get_ydata()
    m = res.diagnostics["mass"]
    assert np.allclose(mass, (m - m[0]) / m[0])  # conserved: its relative drift


def test_a_3d_run_shows_a_slice(runs):
    res = runplot.load_run(runs["tg3"])
    fig = runplot.particles_figure(res, "pressure", [1])
    ax = _panels(fig)["snapshot 1"]
    fluid, _ = _particles(ax)
    x, p = res.snapshots[1][2]["x"], res.snapshots[1][2]["pressure"]
    dx = res.params["dx"]
    z0 = res.snapshots[0][2]["x"][:, 2]
    zm = z0[np.argmin(np.abs(z0 - 0.5 * (z0.min() + z0.max())))]
    keep = np.abs(x[:, 2] - zm) < 0.5 * dx
    assert 0 < keep.sum() < len(x) and "slice |z - " in ax.get_title()
    assert np.array_equal(np.asarray(fluid.get_array()), p[keep])
    assert np.array_equal(fluid.get_offsets(), x[keep][:, :2])


def test_snapshot_choice():
    t = [0.0, 0.1, 0.2, 0.3, 0.4]
    assert runplot.select(t) == [0, 2, 4]
    assert runplot.select(t, "0,-1") == [0, 4] and runplot.select(t, [-1, 4, 1]) == [4, 1]
    assert runplot.select(t, "all") == [0, 1, 2, 3, 4]
    assert runplot.select(t, times="0.09,0.31") == [1, 3] and runplot.select([0.0]) == [0]
    with pytest.raises(InputError, match="snapshot 5 is out of range: the run has 5 snapshots"):
        runplot.select(t, "0,5")
    with pytest.raises(InputError, match="not both"):
        runplot.select(t, "0", "0.1")
    with pytest.raises(InputError, match="comma-separated"):
        runplot.select(t, "first")
    with pytest.raises(InputError, match="at most|--animate"):
        runplot.select(list(range(30)), "all")


def test_bad_input_is_refused(runs, capsys):
    db, d = runs["db"], runs["dir"]
    with pytest.raises(InputError, match=r"unknown field 'presure'; available: density, mass, pressure, "
                                         r"smoothing_length, velocity.*Did you mean 'pressure'"):
        warp_sph.plot_run(db, out=str(d / "x.png"), field="presure")
    with pytest.raises(InputError, match=r"ck.h5 is a checkpoint .*warp-sph info .*ck.h5"):
        warp_sph.plot_run(runs["ck"])
    with pytest.raises(InputError, match="the folder .*nope does not exist; create it first"):
        warp_sph.plot_run(db, out=str(d / "nope" / "f.png"))
    with pytest.raises(InputError, match="--animate writes a GIF"):
        warp_sph.plot_run(db, out=str(d / "x.png"), animate=str(d / "x.mp4"))
    with pytest.raises(InputError, match="suffix names no image format"):
        warp_sph.plot_run(db, out=str(d / "x.h5"))
    study = d / "study.h5"
    with h5py.File(study, "w") as f:
        f.attrs["layout"] = "warp-sph study table v1"
    with pytest.raises(InputError, match="is a study table: its figure is `warp-sph study ... --plot"):
        warp_sph.plot_run(str(study))
    (d / "notes.h5").write_text("not HDF5")
    capsys.readouterr()
    for argv, msg in ((["plot", db, "--field", "nonsense"], "available: density"),
                      (["plot", runs["ck"]], "is a checkpoint"),
                      (["plot", str(d / "notes.h5")], "corrupt or truncated HDF5"),
                      (["plot", str(d / "missing.h5")], "no such run file"),
                      (["plot", db, "--snapshots", "0,99"], "out of range")):
        assert cli.main(argv) == 2, argv
        assert msg in capsys.readouterr().err
    assert not list(d.glob("x*.png")) and not (d / "nope").exists()


def test_without_matplotlib_it_says_how_to_install(runs, monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib.figure", None)
    monkeypatch.setitem(sys.modules, "matplotlib.backends.backend_agg", None)
    with pytest.raises(InputError, match=r"plotting needs matplotlib: pip install 'warp-sph\[plot\]'"):
        warp_sph.plot_run(runs["db"], out=str(runs["dir"] / "y.png"))
