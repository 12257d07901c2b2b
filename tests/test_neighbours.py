"""The cell grid's neighbour search against brute force: identical pair sets in 1/2/3-D, periodic, bounded
and mixed axes, uniform and variable h, negative coordinates."""

import numpy as np
import pytest
import reference as ref
from hypothesis import given, settings
from hypothesis import strategies as st

import warp_sph
from conftest import DEVICE


def _cloud(seed, dim, periodic, variable_h, n=120, lo=-3.0, hi=-1.0):
    rng = np.random.default_rng(seed)
    L = hi - lo
    x = rng.uniform(lo, hi, (n, dim))
    spacing = L / n ** (1.0 / dim)
    h = 1.2 * spacing * (1.0 + (rng.uniform(-0.4, 0.4, n) if variable_h else 0.0))
    h = np.minimum(h, 0.24 * L)  # periodic boxes need L > 2 R h_max (R = 2)
    box = np.array([[lo, hi]] * dim)
    return warp_sph.Particles(x, spacing**dim, h, box=box, periodic=periodic)


def _check(p, kernel="wendland_c2", **kw):
    R = warp_sph.get_kernel(kernel).support
    ev = warp_sph.Evaluator(p, kernel, **kw)
    i, j = ev.pairs()
    ri, rj = ref.pairs(p.positions, p.h, R, p.box, p.periodic)
    assert len(i) == len(ri) and np.array_equal(i, ri) and np.array_equal(j, rj)
    return len(i)


@pytest.mark.parametrize("dim", [1, 2, 3])
@pytest.mark.parametrize("periodic", [False, True])
@pytest.mark.parametrize("variable_h", [False, True])
def test_pairs_match_brute_force(dim, periodic, variable_h):
    p = _cloud(dim * 10 + periodic * 2 + variable_h, dim, periodic, variable_h, n=[40, 150, 300][dim - 1])
    npairs = _check(p)
    assert npairs > 2 * p.n  # the set is dense enough for the comparison to mean something


@pytest.mark.parametrize("periodic", [(True, False), (False, True, True)])
def test_mixed_periodic_axes(periodic):
    p = _cloud(7, len(periodic), periodic, True, n=200)
    _check(p)


def test_periodic_pairs_cross_the_faces():
    p = _cloud(3, 2, True, False, n=200)
    i, j = warp_sph.Evaluator(p).pairs()
    d = p.positions[i] - p.positions[j]
    assert np.any(np.abs(d) > 0.5 * 2.0)  # some pairs are neighbours only through the wrap


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), dim=st.integers(1, 3), periodic=st.booleans(), variable_h=st.booleans(),
       lo=st.floats(-50, 50), kernel=st.sampled_from(["cubic", "quintic"]))
def test_pairs_random_clouds(seed, dim, periodic, variable_h, lo, kernel):
    n = [30, 80, 150][dim - 1]
    rng = np.random.default_rng(seed)
    L = rng.uniform(0.5, 4.0)
    x = rng.uniform(lo, lo + L, (n, dim))
    spacing = L / n ** (1.0 / dim)
    R = warp_sph.get_kernel(kernel).support
    h = spacing * rng.uniform(0.6, 1.4, n)
    if periodic:
        h = np.minimum(h, 0.49 * L / R)
    p = warp_sph.Particles(x, spacing**dim, h, box=[[lo, lo + L]] * dim, periodic=periodic)
    _check(p, kernel)


def test_periodic_box_too_small_is_refused():
    p = warp_sph.lattice(4, 2, h_factor=1.3)  # L = 4 dx < 2 * 2.6 dx
    with pytest.raises(warp_sph.InputError, match="twice the kernel support"):
        warp_sph.Evaluator(p)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("periodic", [False, True])
def test_finer_cells_find_the_same_pairs(dim, periodic):
    # cells of half the search radius (5 x 5 (x 5) cells walked): the same pairs as brute force, with fewer cells
    # of half the width in the grid
    p = _cloud(40 + dim + periodic, dim, periodic, True, n=[0, 400, 600][dim - 1])
    coarse = warp_sph.Evaluator(p).grid
    fine = warp_sph.Evaluator(p, cell_divisions=2).grid
    assert fine.divisions == 2 and np.all(fine.cell[:dim] < 0.75 * coarse.cell[:dim])
    assert _check(p, cell_divisions=2) > 2 * p.n


def test_a_dam_break_is_the_same_run_with_finer_cells():
    # the cell size changes which candidates are tested and the sort order, never the pairs: the same steps and
    # the same fields to round-off (the summation order follows the cell order)
    a = warp_sph.simulate("dam_break", dx=0.1, t_end=10.0, max_steps=60)
    b = warp_sph.simulate("dam_break", dx=0.1, t_end=10.0, max_steps=60, cell_divisions=2)
    assert warp_sph.build_solver("dam_break", dx=0.1, cell_divisions=2).grid.divisions == 2
    assert a.status == b.status and a.steps == b.steps == 60
    for k in ("x", "velocity", "density"):
        scale = np.abs(a.fields[k]).max()
        assert scale > 0 and np.abs(a.fields[k] - b.fields[k]).max() <= 1e-6 * scale, k


def _grid(p, skin=0.0, search="cells"):
    import warp_sph.base.config
    from warp_sph.neighbours.nlist import NeighbourGrid

    warp_sph.base.config.init()
    import warp as wp

    x3 = np.zeros((p.n, 3))
    x3[:, : p.dim] = p.positions
    x = wp.array(x3, dtype=wp.vec3d, device=DEVICE)
    R = warp_sph.get_kernel("wendland_c2").support
    g = NeighbourGrid(x, p.dim, R * float(np.max(p.h)), R, p.box, p.periodic, "float64", DEVICE, skin=skin,
                      search=search)
    return g, x


def _cells(g):
    start = g.cells.cell_start.numpy().copy()  # (copies: on the CPU numpy() is a view of the device array)
    ids = g.cells.cell_ids.numpy()[: g.n].copy()
    return start, ids


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("periodic", [False, True])
def test_cell_grid_is_the_hash_grid_walked_in_its_order(dim, periodic):
    """The grid's counting sort gives each cell its points in increasing index, numbered as Warp's HashGrid numbers
    cells (x fastest, wrapped): its point order is the one wp.HashGrid.build gives (bit-identical sums depend on
    it), and every point sits in the cell of its position."""
    import warp as wp

    p = _cloud(7 + dim + periodic, dim, periodic, True, n=[0, 400, 600][dim - 1])
    g, x = _grid(p)
    g.build(x)
    start, ids = _cells(g)
    assert np.array_equal(np.sort(ids), np.arange(p.n))  # a permutation
    assert start[0] == 0 and start[-1] == p.n and np.all(np.diff(start) >= 0)
    scaled = x.numpy() * np.asarray(g.context.inv_cell)
    d = np.asarray(g.dims)
    c = np.floor(scaled).astype(int) % d
    lin = (c[:, 2] * d[1] + c[:, 1]) * d[0] + c[:, 0]
    for k in range(len(start) - 1):
        seg = ids[start[k]: start[k + 1]]
        assert np.all(np.diff(seg) > 0) and np.all(lin[seg] == k)
    hg = wp.HashGrid(*g.dims, device=DEVICE, dtype=wp.float64)
    hg.build(wp.array(scaled, dtype=wp.vec3d, device=DEVICE), 1.0)

    @wp.kernel
    def point_ids(grid: wp.uint64, out: wp.array(dtype=wp.int32)):
        t = wp.tid()
        out[t] = wp.hash_grid_point_id(grid, t)

    out = wp.zeros(p.n, dtype=wp.int32, device=DEVICE)
    wp.launch(point_ids, dim=p.n, inputs=[hg.id, out], device=DEVICE)
    assert np.array_equal(out.numpy(), ids)


def test_cell_grid_build_is_gated_and_repeatable():
    """A build with the flag down leaves the cells as they were (what lets a neighbour list's grid be rebuilt only
    with the list, on the device); the per-cell counts return to zero after every build, so the next one starts
    clean; a NaN position lands in some cell instead of indexing outside the grid."""
    import warp as wp

    p = _cloud(3, 2, False, False, n=300)
    g, x = _grid(p)
    g.build(x)
    start0, ids0 = _cells(g)
    moved = x.numpy().copy()
    moved[:, 0] = moved[::-1, 0].copy()
    x.assign(moved)
    g._build_grid(x, wp.zeros(1, dtype=wp.int32, device=DEVICE))
    assert np.array_equal(_cells(g)[1], ids0) and np.array_equal(_cells(g)[0], start0)
    assert not g.cells.counts.numpy().any()
    g.build(x)
    start1, ids1 = _cells(g)
    assert not np.array_equal(ids1, ids0) and not g.cells.counts.numpy().any()
    g.build(x)
    assert np.array_equal(_cells(g)[1], ids1)  # the same order whatever the scatter's timing
    bad = moved.copy()
    bad[5] = np.nan
    x.assign(bad)
    g.build(x)
    start2, ids2 = _cells(g)
    assert start2[-1] == p.n and np.array_equal(np.sort(ids2), np.arange(p.n))


@pytest.mark.parametrize("dim,periodic", [(1, True), (2, False), (2, True), (3, (True, False, True))])
def test_the_two_searches_give_the_same_sums(dim, periodic):
    """Warp's HashGrid (the default) and the library's own cells number and sort the cells alike: every operator
    gives the same result bit for bit, through a grid walk and through a neighbour list."""
    p = _cloud(60 + dim, dim, periodic, True, n=[60, 300, 500][dim - 1])
    f = np.sin(3.0 * p.positions[:, 0]) + p.positions[:, -1] ** 2
    for listed in (False, True):
        a = warp_sph.Evaluator(p, neighbour_list=listed)
        b = warp_sph.Evaluator(p, neighbour_list=listed, neighbour_search="cells")
        assert a.grid.search == "hashgrid" and b.grid.search == "cells"
        for op in ("classic", "renormalised", "lacome_strong"):
            ga, gb = a.gradient(f, op), b.gradient(f, op)
            assert np.abs(ga).max() > 0 and np.array_equal(ga, gb), (op, listed)
        assert all(np.array_equal(u, v) for u, v in zip(a.pairs(), b.pairs()))


def test_runs_are_bit_identical_under_both_searches():
    """A dam break (walls, a neighbour list refilled as the fluid moves, cell sorts) and a shallow-water run give
    the same steps and fields to the last bit with either search on the CPU. On CUDA the lists are the same but
    the two searches' listed kernels are different code, which the compiler may contract into FMAs differently:
    an H100 gave a first difference of 1.1e-16 after 22 steps (bench/studies/cuda_divergence.py), so there the
    fields agree to round-off."""
    for case, kw in (("dam_break", dict(dx=0.1, t_end=10.0, max_steps=80)), ("stoker", dict(dx=0.1, t_end=0.3))):
        a = warp_sph.simulate(case, device=DEVICE, **kw)
        b = warp_sph.simulate(case, device=DEVICE, neighbour_search="cells", **kw)
        assert a.status == b.status == "ok" and a.steps == b.steps
        for k, v in a.fields.items():
            if DEVICE == "cpu":
                assert np.array_equal(v, b.fields[k]), (case, k)
            else:
                np.testing.assert_allclose(v, b.fields[k], rtol=0, atol=1e-9 * max(1.0, np.abs(v).max()))


def test_point_queries_find_the_same_particles_under_both_searches():
    import warp as wp

    from warp_sph.plugin import pair_geometry, point_gather_kernel

    @wp.struct
    class Args:
        out: wp.array(dtype=wp.float64)

    @wp.func
    def init(a: Args, k: int):
        return wp.float64(0.0)

    @wp.func
    def pair(a: Args, q: pair_geometry("float64"), acc: wp.float64):
        return acc * wp.float64(1.0000001) + wp.float64(q.j + 1) * q.r  # order-sensitive on purpose

    @wp.func
    def finish(a: Args, k: int, acc: wp.float64):
        a.out[k] = acc

    p = _cloud(5, 2, True, True, n=300)
    k = point_gather_kernel("test_probe", "float64", (True, True), Args, init, pair, finish)
    pts = np.zeros((40, 3))
    pts[:, :2] = np.random.default_rng(1).uniform(-3, -1, (40, 2))
    out = {}
    for search in ("hashgrid", "cells"):
        g, x = _grid(p, search=search)
        g.build(x)
        h = wp.array(p.h, dtype=wp.float64, device=DEVICE)
        a = Args()
        a.out = wp.zeros(40, dtype=wp.float64, device=DEVICE)
        k.launch(g, wp.array(pts, dtype=wp.vec3d, device=DEVICE), x, h, a)
        out[search] = a.out.numpy().copy()
    assert np.count_nonzero(out["cells"]) > 30 and np.array_equal(out["hashgrid"], out["cells"])


def test_an_unknown_search_is_refused():
    with pytest.raises(warp_sph.InputError, match="unknown neighbour search 'kdtree': choose one of hashgrid, cells"):
        warp_sph.Evaluator(warp_sph.lattice(8, 2), neighbour_search="kdtree")
    with pytest.raises(warp_sph.InputError, match="neighbour_search"):
        warp_sph.check_run("dam_break", neighbour_search="kdtree")


def test_a_chunked_hashgrid_finds_every_pair_as_the_points_move():
    """On CUDA a listed HashGrid is built once per chunk of steps (NeighbourGrid.chunk_start) and its queries reach
    the displacement since then farther (a bound kept on the device): as the points drift over several refills
    of the list, the pairs are those of brute force at every step (forced here on the CPU)."""
    import warp as wp

    from warp_sph.neighbours.gather import pair_list

    p = _cloud(11, 2, (True, False), True, n=400)
    g, x = _grid(p, skin=0.15, search="hashgrid")
    h = wp.array(p.h, dtype=wp.float64, device=DEVICE)
    rng = np.random.default_rng(2)
    pos = p.positions.copy()
    R = warp_sph.get_kernel("wendland_c2").support
    refills = 0
    for step in range(24):
        if step % 12 == 0:
            g.chunk_start(x, force=True)
            assert g.chunked and int(g.context.drift.numpy()[0]) == 0
        pos += rng.normal(0.0, 0.015, pos.shape)  # ~a quarter of a cell over a chunk
        pos[:, 0] = p.box[0][0] + np.mod(pos[:, 0] - p.box[0][0], p.box[0][1] - p.box[0][0])
        x3 = np.zeros((p.n, 3))
        x3[:, :2] = pos
        x.assign(x3)
        g.build(x)
        i, j = pair_list(g, x, h)
        ri, rj = ref.pairs(pos, p.h, R, p.box, p.periodic)
        assert np.array_equal(i, ri) and np.array_equal(j, rj), step
        refills = int(g.rebuilds.numpy()[0])
    assert refills >= 3 and int(g.context.drift.numpy()[0]) > 0  # the list was refilled from a stale grid


def test_a_run_with_a_chunked_hashgrid_is_the_same_run(monkeypatch):
    """The dam break with the grid built once per chunk (the CUDA path, forced on the CPU), cell sorts and list
    refills included: the same steps and the fields of the every-step grid to round-off (the rows list the same
    neighbours, possibly in another order)."""
    from warp_sph.neighbours.nlist import NeighbourGrid

    kw = dict(dx=0.1, t_end=10.0, max_steps=150, reorder_every=40)
    a = warp_sph.simulate("dam_break", **kw)
    orig = NeighbourGrid.chunk_start
    monkeypatch.setattr(NeighbourGrid, "chunk_start", lambda self, x, force=False: orig(self, x, force=True))
    b = warp_sph.simulate("dam_break", **kw)
    assert b.summary["neighbour_list"]["rebuilds"] >= 3
    assert a.status == b.status == "ok" and a.steps == b.steps
    for k, v in a.fields.items():
        np.testing.assert_allclose(b.fields[k], v, rtol=0, atol=1e-9 * max(1.0, np.abs(v).max()), err_msg=k)
