"""The neighbour list (NeighbourGrid with a skin, scheme parameter neighbour_skin) changes which candidates a pass
visits, never which pairs interact: the pair sets are compared with the grid query's exactly while the particles
move (refills on the device when one has moved by half the skin), across a sort by cell (which invalidates the
list), with rows over capacity (which query the grid), on a periodic set (minimum image in the staleness test);
a run with a list agrees with one without to round-off (another summation order)."""

import numpy as np
import pytest
import warp as wp
from warp_sph.particles import make_set

import warp_sph
from warp_sph.base import launch
from warp_sph import InputError
from warp_sph.neighbours.gather import pair_list
from warp_sph.neighbours.nlist import NeighbourGrid
from warp_sph.neighbours.order import CellOrder

from conftest import DEVICE

SUPPORT = 2.0


def _grids(p, skin, **kw):
    x = np.zeros((p.n, 3))
    x[:, :2] = p.positions
    xw = wp.array(x, dtype=wp.vec3d, device=DEVICE)
    hw = wp.array(p.h, dtype=wp.float64, device=DEVICE)
    radius = SUPPORT * float(p.h.max())
    ref = NeighbourGrid(xw, 2, radius, SUPPORT, p.box, p.periodic, "float64", DEVICE)
    lst = NeighbourGrid(xw, 2, radius, SUPPORT, p.box, p.periodic, "float64", DEVICE, skin=skin, **kw)
    return xw, hw, ref, lst, radius


def _same_pairs(xw, hw, ref, lst):
    ref.build(xw)
    lst.build(xw)
    a, b = pair_list(ref, xw, hw), pair_list(lst, xw, hw)
    assert len(a[0]) > 0
    return np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


def test_the_list_has_the_grid_querys_pairs_while_particles_move_and_wrap(monkeypatch):
    monkeypatch.setattr(launch, "SPLIT_MIN", 64)  # the refill and the pair passes split over threads, as in a run
    monkeypatch.setenv("WARP_SPH_THREADS", "2")
    p = make_set("jittered", 20, 2)  # periodic unit square
    assert all(p.periodic)
    xw, hw, ref, lst, radius = _grids(p, 0.2)
    assert lst.listed and not ref.listed
    rng = np.random.default_rng(5)
    x = xw.numpy()
    steps = 12
    for _ in range(steps):
        assert _same_pairs(xw, hw, ref, lst)
        d = rng.standard_normal((p.n, 2))
        d *= 0.04 * radius / np.linalg.norm(d, axis=1, keepdims=True)  # 0.04 R h: half the skin in ~3 steps
        x[:, :2] = np.mod(x[:, :2] + d, 1.0)  # wrapped into the box: the staleness test takes the minimum image
        xw.assign(x)
    assert _same_pairs(xw, hw, ref, lst)
    s = lst.list_summary()
    assert 2 <= s["rebuilds"] <= steps - 2, s  # refilled when needed, reused in between
    assert s["rows_over_capacity"] == 0 and ref.list_summary() is None


def test_rows_over_capacity_query_the_grid_while_particles_move():
    # on the CPU the grid is rebuilt only with the list: between refills its points are up to skin r / 2 from
    # where they are, and a row over capacity must still find every pair (the query reaches that much farther)
    p = make_set("jittered", 16, 2)
    xw, hw, ref, lst, radius = _grids(p, 0.3, capacity_factor=0.3)
    rng = np.random.default_rng(7)
    x = xw.numpy()
    for _ in range(10):
        assert _same_pairs(xw, hw, ref, lst)
        assert lst.list_summary()["rows_over_capacity"] > 0
        d = rng.standard_normal((p.n, 2))
        d *= 0.06 * radius / np.linalg.norm(d, axis=1, keepdims=True)  # half the skin (0.15 R h) in ~3 steps
        x[:, :2] = np.mod(x[:, :2] + d, 1.0)
        xw.assign(x)
    assert 2 <= lst.list_summary()["rebuilds"] <= 8


def test_a_sort_by_cell_invalidates_the_list():
    p = make_set("jittered", 16, 2)
    perm = np.random.default_rng(2).permutation(p.n)
    p = warp_sph.Particles(p.positions[perm], p.volumes[perm], p.h[perm], box=p.box, periodic=p.periodic)
    xw, hw, ref, lst, _ = _grids(p, 0.2)
    assert _same_pairs(xw, hw, ref, lst)
    CellOrder(lst, {"x": (xw, "vec"), "h": (hw, "scalar")}).apply(xw)  # slots permuted, no particle moved
    assert _same_pairs(xw, hw, ref, lst)
    assert lst.list_summary()["rebuilds"] == 1


def test_refusals():
    p = make_set("jittered", 8, 2)
    with pytest.raises(InputError, match="skin"):
        _grids(p, -0.1)
    # (a periodic box that holds the search radius but not the list's (1 + skin) times it: the grid, below)
    with pytest.raises(InputError, match="neighbour_skin"):
        warp_sph.simulate("dam_break", dx=0.1, t_end=0.01, neighbour_skin=3.0, device=DEVICE)


def test_a_run_with_a_list_agrees_with_one_without():
    # the classic pair without shifting (few passes to compile twice); sorts every chunk, so the list is
    # invalidated by CellOrder in the run as well as refilled for displacement
    kw = dict(dx=0.1, t_end=0.2, operators={"divergence": "classic", "pressure_gradient": "conservative"},
              shifting=False, reorder_every=20, device=DEVICE)
    a = warp_sph.simulate("dam_break", neighbour_skin=0.0, **kw)
    b = warp_sph.simulate("dam_break", neighbour_skin=0.2, **kw)
    assert a.status == b.status == "ok" and a.steps == b.steps
    assert a.summary["neighbour_list"] is None
    s = b.summary["neighbour_list"]
    assert a.summary["cell_sorts"] <= s["rebuilds"] < b.steps, s
    assert b.summary["pairs"] == a.summary["pairs"]
    np.testing.assert_allclose(b.fields["x"], a.fields["x"], rtol=0, atol=1e-10)
    np.testing.assert_allclose(b.fields["velocity"], a.fields["velocity"], rtol=0, atol=1e-9)
    for k, v in a.errors.items():  # (NaN in both where the run ends before the error's first reference time)
        assert (np.isnan(v) and np.isnan(b.errors[k])) or abs(b.errors[k] - v) <= 1e-9 * max(1.0, abs(v)), k


def test_wall_rows_with_only_fluid_neighbours_change_no_bit(monkeypatch):
    # the listed dam break keeps only the fluid neighbours in the wall rows (only the wall pass reads them, and
    # only those): the same bits as with complete wall rows, far fewer listed candidates
    kw = dict(dx=0.1, t_end=0.1, operators={"divergence": "classic", "pressure_gradient": "conservative"},
              shifting=False, neighbour_skin=0.2, device=DEVICE)
    s = warp_sph.build_solver("dam_break", **kw)
    assert s.grid.row_split == s.nf < s.n
    count = s.grid.context.count.numpy()
    assert count[s.nf:].mean() < 0.5 * count[: s.nf].mean()
    a = warp_sph.simulate("dam_break", **kw)
    monkeypatch.setattr(NeighbourGrid, "restrict_rows", lambda self, split: None)
    b = warp_sph.simulate("dam_break", **kw)
    assert a.steps == b.steps
    for k in a.fields:
        assert np.array_equal(a.fields[k], b.fields[k]), k


def test_a_pass_over_truncated_rows_is_refused():
    p = make_set("jittered", 12, 2)
    xw, hw, ref, lst, _ = _grids(p, 0.2)
    lst.restrict_rows(p.n // 2)
    lst.build(xw)
    with pytest.raises(RuntimeError, match=r"rows 0\.\.144 of a neighbour list whose rows from 72 keep only"):
        pair_list(lst, xw, hw)
    lst.restrict_rows(p.n)  # back to complete rows: the same pairs as the grid's
    assert _same_pairs(xw, hw, ref, lst)


def test_a_list_that_does_not_fit_falls_back_to_the_grid(monkeypatch):
    # more slots than the list may index: the grid is built without a list (a warning, the reason in the run's
    # summary) and the run is the grid's, bit for bit
    from warp_sph.neighbours import nlist as nb

    kw = dict(dx=0.1, t_end=0.05, operators={"divergence": "classic", "pressure_gradient": "conservative"},
              shifting=False, device=DEVICE)
    a = warp_sph.simulate("dam_break", neighbour_skin=0.0, **kw)
    monkeypatch.setattr(nb, "LIST_MAX_AXIS", 100)
    with pytest.warns(UserWarning, match="exceed the int32 indexing of the list .*the grid is queried instead"):
        b = warp_sph.simulate("dam_break", neighbour_skin=0.15, **kw)
    assert b.summary["neighbour_list"]["skin"] == 0.0 and "neighbour_skin=0" in b.summary["neighbour_list"]["fallback"]
    assert a.steps == b.steps
    for k in a.fields:
        assert np.array_equal(a.fields[k], b.fields[k]), k


def test_a_periodic_box_too_short_for_the_skin_falls_back_to_the_grid():
    # a periodic axis longer than twice the search radius but not than twice the list's (1 + skin) radius: the
    # grid runs (the minimum image is unique for it), with the reason, instead of refusing the set
    x = wp.array(np.random.default_rng(3).uniform(0.0, 1.0, (60, 3)) * [1.0, 1.0, 0.0], dtype=wp.vec3d,
                 device=DEVICE)
    with pytest.warns(UserWarning, match="periodic axis 0 .* not longer than twice the list's radius"):
        g = NeighbourGrid(x, 2, 0.46, SUPPORT, [[0.0, 1.0], [0.0, 1.0]], (True, True), "float64", DEVICE, skin=0.15)
    assert not g.listed and g.skin == 0.0 and "grid is queried instead" in g.list_summary()["fallback"]
    with pytest.raises(InputError, match="periodic axis 0"):  # too short for the search radius itself: refused
        NeighbourGrid(x, 2, 0.51, SUPPORT, [[0.0, 1.0], [0.0, 1.0]], (True, True), "float64", DEVICE, skin=0.15)


def test_a_list_larger_than_half_the_free_memory_falls_back_to_the_grid(monkeypatch):
    from warp_sph.neighbours import nlist as nb

    x = wp.array(np.random.default_rng(5).uniform(0.0, 1.0, (200, 3)) * [1.0, 1.0, 0.0], dtype=wp.vec3d,
                 device=DEVICE)
    monkeypatch.setattr(nb, "free_memory", lambda device: 1000)  # bytes: far less than the rows need
    with pytest.warns(UserWarning, match=r"GiB, more than half of the 0.0 GiB free on .*the grid is queried instead"):
        g = NeighbourGrid(x, 2, 0.2, SUPPORT, [[0.0, 1.0], [0.0, 1.0]], (False, False), "float64", DEVICE, skin=0.15)
    assert not g.listed and g.list_summary()["skin"] == 0.0
    monkeypatch.setattr(nb, "free_memory", lambda device: None)  # not known: the list is built
    assert NeighbourGrid(x, 2, 0.2, SUPPORT, [[0.0, 1.0], [0.0, 1.0]], (False, False), "float64", DEVICE,
                         skin=0.15).listed


def test_an_evaluator_with_a_list_gives_the_grids_gradients_bit_for_bit():
    # a set that does not move: the list holds the grid query's candidates in the query's order, so every pass
    # (the correction matrices of renormalised included) sums the same pairs in the same order
    p = make_set("jittered", 16, 2)
    f = np.sin(2 * np.pi * p.positions[:, 0]) * np.cos(2 * np.pi * p.positions[:, 1])
    listed = warp_sph.Evaluator(p, device=DEVICE, neighbour_list=True)
    assert listed.grid.listed and listed.grid.list_summary()["rows_over_capacity"] == 0
    plain = warp_sph.Evaluator(p, device=DEVICE)
    for op in ("classic", "renormalised"):
        assert np.array_equal(listed.gradient(f, op), plain.gradient(f, op)), op
    with pytest.raises(InputError, match="neighbour_list must be True or False"):
        warp_sph.Evaluator(p, device=DEVICE, neighbour_list="yes")
