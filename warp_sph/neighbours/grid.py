# NOTE: no `from __future__ import annotations` here: Warp must evaluate kernel annotations.
"""Neighbour search on a uniform cell grid: the loop context, the candidate test, the grids and the cell walk.

The grid works in scaled coordinates with unit cells: axis a is divided by its own cell width w_a, so every axis
can tile its box exactly. A periodic axis of length L gets n_a = floor(L / r) cells of width L / n_a >= r; cell
coordinates wrap modulo the grid dimension, so a query near one face visits the cells of the opposite
face and the minimum image (compiled into the loop per periodic axis) gives the right separation. Bounded axes
get cells of width >= r and one empty cell of padding each side, so the wrap of the hash lands in empty cells. In
2-D the grid has one z layer (1-D: one y and z layer). Pairs interact when r_ij < R max(h_i, h_j) (two-sided
search for variable h).

Two searches share that layout (``NeighbourGrid(search=...)``, the schemes' ``neighbour_search``):

* ``"hashgrid"`` (the default; :mod:`.hashgrid`): Warp's ``wp.HashGrid``, built over the positions in grid
  coordinates (a scaled copy, cell width 1) and queried with ``wp.hash_grid_query`` in every loop; thread ->
  particle through ``wp.hash_grid_point_id``. Its build is a radix sort on the host's or the device's side: it
  cannot be gated by a device flag, so on CUDA a neighbour list's grid is rebuilt every step (on the CPU a recorded
  step skips it between refills, launch.when), and it cannot sit in a conditional graph node's body
  (bench/studies/conditional_probe.py).
* ``"cells"``: the library's own grid (``CellGrid``, :mod:`.cells`), laid out and walked as Warp's is — cells numbered x
  fastest, then y, then z, a query visiting them in that order and a cell's points in increasing index — built by
  a counting sort in Warp kernels (count per cell, a prefix sum, a scatter, each cell's points put in index
  order), every kernel gated by a device flag: a neighbour list's grid is rebuilt only with the list, and while
  the flag is down the build costs a few empty launches, with no host synchronisation and no conditional node.
  The walk takes a row of cells as one range of the sorted ids (3 ranges per query in 2-D, 9 in 3-D, instead of
  9 and 27 cells).

Both number the cells the same way and both sorts are stable, so a query meets the same candidates in the same
order: the two searches give the same sums, bit for bit (tests/test_neighbours.py).

Every neighbour loop is built by :func:`warp_sph.gather.gather_kernel` from the pieces defined here: the
:func:`neighbour_context` struct it receives, the thread -> particle map :func:`particle_index_func`, the cell
walk :func:`cell_funcs` and the one candidate filter :func:`neighbour_test_func`.
"""

import functools
import os

import warp as wp

from ..base.types import warp_types

MAX_CELLS = 1 << 24  # caps grid memory (about 8 bytes per cell); coarser cells only add candidates


#: the neighbour searches (NeighbourGrid's ``search``; see the module docstring), the default first
SEARCHES = ("hashgrid", "cells")


#: the grid's prefix sum over cells: each thread sums (then scans) this many consecutive entries, one level per
#: factor, the top level (<= SCAN_BLOCK entries) on one thread
SCAN_BLOCK = 128


#: the default cells per search radius along each axis (NeighbourGrid's cell_divisions; 1: cells of width >= r,
#: 3 x 3 (x 3) cells walked per query; 2: width >= r / 2, 5 x 5 (x 5) cells, fewer candidates). A periodic axis keeps
#: 1 where 2 would leave fewer than 2 cell_divisions + 1 cells (a query must not wrap onto a cell twice); the pairs
#: found never depend on it, only the candidates tested.
CELL_DIVISIONS = 1


@functools.cache
def neighbour_context(dtype: str):
    """The struct every neighbour loop receives: grid, cell scaling, box lengths, search radius, launch offset."""
    T, vec, _ = warp_types(dtype)

    @wp.struct
    class NeighbourContext:
        # the grid (NeighbourGrid): cell c (cell_funcs' numbering) holds the points cell_ids[cell_start[c] ..
        # cell_start[c + 1] - 1] in increasing index; dims cells along x, y, z
        cell_start: wp.array(dtype=wp.int32)
        cell_ids: wp.array(dtype=wp.int32)
        grid: wp.uint64  # the wp.HashGrid of search "hashgrid" (its id; 0 with the own cells)
        dims: wp.vec3i
        inv_cell: vec  # grid coordinates = cw_mul(x, inv_cell), unit cells
        query_radius: T  # search radius in grid coordinates
        box_len: vec  # periodic box lengths (used on periodic axes only)
        support: T  # R: pairs with r < R max(h_i, h_j) interact
        offset: int  # first thread index of this launch (CPU launches split over threads)
        # the neighbour list (a grid built with skin > 0; see NeighbourGrid): slot k of particle i's candidates
        # is nbr[k, i], count[i] of them (more than cap: the row overflowed, the loop queries the grid instead);
        # on CUDA slot k of consecutive particles is contiguous (coalesced), on the CPU a particle's row is (the
        # array is then the transposed view of an (n, cap) one)
        count: wp.array(dtype=wp.int32)
        nbr: wp.array2d(dtype=wp.int32)
        cap: int
        # a HashGrid built before the points last moved (NeighbourGrid.chunk_start): the largest displacement since
        # its build, drift[0] quanta of drift_quantum grid units, which every HashGrid query adds to its radius
        drift: wp.array(dtype=wp.int32)
        drift_quantum: T

    return NeighbourContext


_CONTEXT_FIELDS = ("cell_start", "cell_ids", "grid", "dims", "inv_cell", "query_radius", "box_len", "support", "count",
                   "nbr", "cap", "drift", "drift_quantum")


def with_offset(ctx, offset: int):
    """A copy of a NeighbourContext whose launch starts at thread `offset` (a piece of a split launch)."""
    c = type(ctx)()
    for name in _CONTEXT_FIELDS:
        setattr(c, name, getattr(ctx, name))
    c.offset = offset
    return c


def shifted_context(ctx, lo: int):
    """The context of the piece of a split launch that starts lo threads after ctx's own first thread (the
    ``shift`` that :func:`warp_sph.base.launch.launch_gather` takes)."""
    return with_offset(ctx, ctx.offset + lo)


@functools.cache
def particle_index_func(dtype: str, ordered: bool, hashgrid: bool = False):
    """(ctx, thread, first) -> particle: the thread's particle in cell order. ordered: the arrays are sorted by
    cell (CellOrder) and thread t owns slot first + t + offset; else the grid's cell-sorted point ids give the
    order (first is then the caller's to test): ``wp.hash_grid_point_id`` of the HashGrid, or the own cells'."""
    ctx_t = neighbour_context(dtype)

    @wp.func
    def particle_index(ctx: ctx_t, t: int, first: int):
        if wp.static(ordered):
            return first + t + ctx.offset
        k = t + ctx.offset
        if wp.static(hashgrid):
            return wp.hash_grid_point_id(ctx.grid, k)
        return ctx.cell_ids[k]

    return particle_index


@functools.cache
def separation_func(dtype: str, periodic: tuple):
    """x_i - x_j with the minimum image on the periodic axes only (wp.static per axis)."""
    T, vec, _ = warp_types(dtype)
    p = tuple(periodic) + (False,) * (3 - len(periodic))

    @wp.func
    def separation(xi: vec, xj: vec, box_len: vec):
        d = xi - xj
        if wp.static(p[0]):
            d[0] = d[0] - box_len[0] * wp.round(d[0] / box_len[0])
        if wp.static(p[1]):
            d[1] = d[1] - box_len[1] * wp.round(d[1] / box_len[1])
        if wp.static(p[2]):
            d[2] = d[2] - box_len[2] * wp.round(d[2] / box_len[2])
        return d

    return separation


@functools.cache
def neighbour_test_func(dtype: str, periodic: tuple):
    """(box_len, R, i, j, x_i, h_i, x_j, h_j) -> (inside, x_ij, r^2): j != i and r_ij < R max(h_i, h_j), minimum
    image on the periodic axes (the context's box_len and support: not the struct, which a call per candidate
    would copy). The one candidate filter of every neighbour loop."""
    T, vec, _ = warp_types(dtype)
    separation = separation_func(dtype, periodic)

    @wp.func
    def neighbour_test(box_len: vec, support: T, i: int, j: int, xi: vec, hi: T, xj: vec, hj: T):
        xij = separation(xi, xj, box_len)
        r2 = wp.dot(xij, xij)
        rc = support * wp.max(hi, hj)
        return j != i and r2 < rc * rc, xij, r2

    return neighbour_test


@functools.cache
def cell_funcs(dtype: str):
    """(point_cell, cell_range, row_span): the grid's numbering and walk, wp.funcs of every loop over cells.

    point_cell(dims, inv_cell, x) = the linear index of the cell of point x: its scaled coordinates floored
    (NaN and coordinates beyond 1e9 cells land in a finite cell, so that a blown-up particle cannot index outside
    the grid), wrapped modulo dims, x fastest, then y, then z; cell_range(dims, p, r) = the first and last cell
    coordinates (vec3i) of a query of radius r about the scaled point p, at most dims cells
    per axis (a wide query visits each cell once); row_span(dims, cell_start, x0, x1, cy, cz) = the one or two
    ranges of sorted ids that hold the points of cells x0..x1 of a row (b0, e0, b1, e1): a walk visits ids
    s in [b0, e0 + e1 - b1), the id cell_ids[s] for s < e0, else cell_ids[s - e0 + b1]. A query walks z, then
    y, then the row's cells from first to last, each cell's points in increasing index: the order of Warp's
    hash-grid query. They take the grid's dims (ctx.dims), not the context: a struct argument is copied per call
    where the compiler does not inline it (on the CPU a dam break ran 35-45 % slower with the context passed per
    cell and per candidate)."""
    T, vec, _ = warp_types(dtype)

    @wp.func
    def cell_coord(v: T):
        c = v
        if not (c > T(-1.0e9)):  # (NaN too)
            c = T(-1.0e9)
        if c > T(1.0e9):
            c = T(1.0e9)
        return int(wp.floor(c))

    @wp.func
    def wrap(c: int, n: int):
        if c >= 0 and c < n:  # (the usual case: no integer division)
            return c
        k = c % n
        if k < 0:
            k += n
        return k

    @wp.func
    def cell_index(dims: wp.vec3i, cx: int, cy: int, cz: int):
        return (wrap(cz, dims[2]) * dims[1] + wrap(cy, dims[1])) * dims[0] + wrap(cx, dims[0])

    @wp.func
    def last_cell(first: int, last: int, n: int):
        if last - first >= n:
            return first + n - 1
        return last

    @wp.func
    def cell_range(dims: wp.vec3i, p: vec, r: T):
        x0 = cell_coord(p[0] - r)
        y0 = cell_coord(p[1] - r)
        z0 = cell_coord(p[2] - r)
        x1 = last_cell(x0, cell_coord(p[0] + r), dims[0])
        y1 = last_cell(y0, cell_coord(p[1] + r), dims[1])
        z1 = last_cell(z0, cell_coord(p[2] + r), dims[2])
        return wp.vec3i(x0, y0, z0), wp.vec3i(x1, y1, z1)

    @wp.func
    def row_span(dims: wp.vec3i, cell_start: wp.array(dtype=wp.int32), x0: int, x1: int, cy: int, cz: int):
        # cells x0..x1 of row (cy, cz) are consecutive in the numbering, so their points are one range of the
        # sorted ids (two where the row wraps on a periodic x axis: first x0..end, then 0..x1), in the order a
        # cell-by-cell walk visits them
        row = cell_index(dims, 0, cy, cz)
        a = wrap(x0, dims[0])
        b = wrap(x1, dims[0])
        if a <= b:
            return cell_start[row + a], cell_start[row + b + 1], 0, 0
        return cell_start[row + a], cell_start[row + dims[0]], cell_start[row], cell_start[row + b + 1]

    @wp.func
    def point_cell(dims: wp.vec3i, inv_cell: vec, x: vec):
        # the cell of a point (the grid's build and the cell order: one definition)
        s = wp.cw_mul(x, inv_cell)
        return cell_index(dims, cell_coord(s[0]), cell_coord(s[1]), cell_coord(s[2]))

    return point_cell, cell_range, row_span


def free_memory(device: str):
    """Bytes free on the device (a GPU's free memory; on the CPU the available physical memory where the OS says,
    else None)."""
    dev = wp.get_device(device)
    if dev.is_cuda:
        return int(dev.free_memory)
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, ValueError, OSError):
        return None
