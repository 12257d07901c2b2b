# NOTE: no `from __future__ import annotations` here: Warp must evaluate kernel annotations.
"""Neighbour search on a uniform cell grid: the loop context, the candidate test, the grid and the cell order.

The grid works in scaled coordinates with unit cells: axis a is divided by its own cell width w_a, so every axis
can tile its box exactly. A periodic axis of length L gets n_a = floor(L / r) cells of width L / n_a >= r; cell
coordinates wrap modulo the grid dimension, so a query near one face visits the cells of the opposite
face and the minimum image (compiled into the loop per periodic axis) gives the right separation. Bounded axes
get cells of width >= r and one empty cell of padding each side, so the wrap of the hash lands in empty cells. In
2-D the grid has one z layer (1-D: one y and z layer). Pairs interact when r_ij < R max(h_i, h_j) (two-sided
search for variable h).

The grid is this module's own (not ``wp.HashGrid``), laid out and walked as Warp's is — cells numbered x fastest,
then y, then z, a query visiting them in that order and a cell's points in increasing index — so that the
candidates come in the same order (the same sums, bit for bit). It is built by a counting sort in Warp kernels
(count per cell, a prefix sum, a scatter, each cell's points put in index order), every kernel gated by a device
flag: a neighbour list's grid is rebuilt only with the list, and while the flag is down the build costs a few
empty launches, with no host synchronisation and no conditional graph node (a ``wp.HashGrid`` build sorts every
step inside a captured graph: Warp's build cannot sit in a conditional node's body, bench/conditional_probe.py).

Every neighbour loop is built by :func:`warp_sph.gather.gather_kernel` from the pieces defined here: the
:func:`neighbour_context` struct it receives, the thread -> particle map :func:`particle_index_func`, the cell
walk :func:`cell_funcs` and the one candidate filter :func:`neighbour_test_func`.
"""

import functools
import math
import os
import warnings

import numpy as np
import warp as wp

from .errors import InputError
from .types import warp_types

MAX_CELLS = 1 << 24  # caps grid memory (about 8 bytes per cell); coarser cells only add candidates
#: the grid's prefix sum over cells: each thread sums (then scans) this many consecutive entries, one level per
#: factor, the top level (<= SCAN_BLOCK entries) on one thread
SCAN_BLOCK = 128
#: cells per search radius along each axis (1: cells of width >= r, 3 x 3 (x 3) cells walked per query; 2: width
#: >= r / 2, 5 x 5 (x 5) cells, fewer candidates). A periodic axis keeps 1 where 2 would leave fewer than
#: 2 CELL_DIVISIONS + 1 cells (a query must not wrap onto a cell twice). Read when a grid is built (bench/targets.py
#: --cell-divisions); the pairs found never depend on it, only the candidates tested.
CELL_DIVISIONS = 1
#: the list's fill split over CPU threads in this many pieces per thread, dealt round-robin (its work is where
#: the fluid is in the grid's point order: two contiguous halves took 0.98 and 0.52 ms in the dam break)
FILL_INTERLEAVE = 4
#: the most entries along one axis of the neighbour list, a 2-D array (slot, particle): Warp indexes an array's
#: axes with int32 and keeps their byte strides in int32, so the particles (rows of 4-byte slots) must stay below
#: 2^29; the whole list may hold more than 2^31 slots. A larger one falls back to grid queries
LIST_MAX_AXIS = 2**29
#: neighbour list rows: capacity = this times the densest row at set-up, + 4 (a longer row queries the grid)
LIST_CAPACITY_FACTOR = 1.5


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

    return NeighbourContext


_CONTEXT_FIELDS = ("cell_start", "cell_ids", "dims", "inv_cell", "query_radius", "box_len", "support", "count", "nbr",
                   "cap")


def with_offset(ctx, offset: int):
    """A copy of a NeighbourContext whose launch starts at thread `offset` (a piece of a split launch)."""
    c = type(ctx)()
    for name in _CONTEXT_FIELDS:
        setattr(c, name, getattr(ctx, name))
    c.offset = offset
    return c


@functools.cache
def particle_index_func(dtype: str, ordered: bool):
    """(ctx, thread, first) -> particle: the thread's particle in cell order. ordered: the arrays are sorted by
    cell (CellOrder) and thread t owns slot first + t + offset; else the grid's cell-sorted point ids give the
    order (first is then the caller's to test)."""
    ctx_t = neighbour_context(dtype)

    @wp.func
    def particle_index(ctx: ctx_t, t: int, first: int):
        if wp.static(ordered):
            return first + t + ctx.offset
        return ctx.cell_ids[t + ctx.offset]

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


# ---------------------------------------------------------------------------------------- the grid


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


@functools.cache
def cell_build_kernels(dtype: str):
    """(count, block_sum, block_scan, scatter, order_cells): the grid's counting sort, every kernel returning at
    once where flag[0] == 0. count: each point's cell, and the points per cell (integer atomics: the counts do not
    depend on the order); block_sum / block_scan: the prefix sum of the counts, one level per SCAN_BLOCK
    (block_sum: each thread sums its block of src into dst; block_scan: each thread writes the exclusive prefix of
    its block of src, starting from offset[its block], into dst, and the last one the total into dst[n]);
    scatter: each point into its cell's range, taking the counts back to 0 (the next build's start); order_cells:
    each cell's points in increasing index (the scatter's order depends on thread timing, this one does not)."""
    T, vec, _ = warp_types(dtype)
    ctx_t = neighbour_context(dtype)
    point_cell, _, _ = cell_funcs(dtype)

    @wp.kernel(enable_backward=False, module="unique")
    def count(flag: wp.array(dtype=wp.int32), ctx: ctx_t, x: wp.array(dtype=vec), cell_of: wp.array(dtype=wp.int32),
              counts: wp.array(dtype=wp.int32)):
        i = wp.tid()
        if flag[0] == 0:
            return
        c = point_cell(ctx.dims, ctx.inv_cell, x[i])
        cell_of[i] = c
        wp.atomic_add(counts, c, 1)

    @wp.kernel(enable_backward=False, module="unique")
    def block_sum(flag: wp.array(dtype=wp.int32), src: wp.array(dtype=wp.int32), n: int, block: int,
                  dst: wp.array(dtype=wp.int32)):
        b = wp.tid()
        if flag[0] == 0:
            return
        total = int(0)
        for k in range(b * block, wp.min(n, (b + 1) * block)):
            total += src[k]
        dst[b] = total

    @wp.kernel(enable_backward=False, module="unique")
    def block_scan(flag: wp.array(dtype=wp.int32), src: wp.array(dtype=wp.int32), n: int, block: int,
                   offset: wp.array(dtype=wp.int32), dst: wp.array(dtype=wp.int32)):
        b = wp.tid()
        if flag[0] == 0:
            return
        run = offset[b]
        end = wp.min(n, (b + 1) * block)
        for k in range(b * block, end):
            dst[k] = run
            run += src[k]
        if end == n:
            dst[n] = run

    @wp.kernel(enable_backward=False, module="unique")
    def scatter(flag: wp.array(dtype=wp.int32), cell_of: wp.array(dtype=wp.int32),
                cell_start: wp.array(dtype=wp.int32), counts: wp.array(dtype=wp.int32),
                cell_ids: wp.array(dtype=wp.int32)):
        i = wp.tid()
        if flag[0] == 0:
            return
        c = cell_of[i]
        k = wp.atomic_sub(counts, c, 1)
        cell_ids[cell_start[c] + k - 1] = i

    @wp.kernel(enable_backward=False, module="unique")
    def order_cells(flag: wp.array(dtype=wp.int32), cell_start: wp.array(dtype=wp.int32),
                    cell_ids: wp.array(dtype=wp.int32)):
        c = wp.tid()
        if flag[0] == 0:
            return
        a = cell_start[c]
        for k in range(a + 1, cell_start[c + 1]):  # insertion sort: a cell holds a few dozen points
            v = cell_ids[k]
            m = k - 1
            while m >= a:  # (the read only where m >= a: Warp's `and` evaluates both sides)
                u = cell_ids[m]
                if u <= v:
                    break
                cell_ids[m + 1] = u
                m -= 1
            cell_ids[m + 1] = v

    return count, block_sum, block_scan, scatter, order_cells


class CellGrid:
    """The grid's arrays for n points over ncell cells and its build (cell_build_kernels), gated by a flag."""

    def __init__(self, n: int, ncell: int, dtype: str, device: str):
        self.n, self.ncell, self.dtype, self.device = n, ncell, dtype, device
        self.cell_of = wp.zeros(max(1, n), dtype=wp.int32, device=device)
        self.counts = wp.zeros(ncell, dtype=wp.int32, device=device)  # 0 between builds
        self.cell_start = wp.zeros(ncell + 1, dtype=wp.int32, device=device)
        self.cell_ids = wp.array(np.arange(max(1, n), dtype=np.int32), dtype=wp.int32, device=device)
        # the prefix sum's levels: sizes[0] = ncell, then one entry per SCAN_BLOCK of the level below
        self.sizes = [ncell]
        while self.sizes[-1] > SCAN_BLOCK:
            self.sizes.append(-(-self.sizes[-1] // SCAN_BLOCK))
        self.sums = [self.counts] + [wp.zeros(m, dtype=wp.int32, device=device) for m in self.sizes[1:]]
        self.offsets = [self.cell_start] + [wp.zeros(m + 1, dtype=wp.int32, device=device) for m in self.sizes[1:]]
        self._top = wp.zeros(1, dtype=wp.int32, device=device)

    def build(self, flag, ctx, x) -> None:
        count, block_sum, block_scan, scatter, order_cells = cell_build_kernels(self.dtype)
        dev, B = self.device, SCAN_BLOCK
        if self.n == 0:
            return
        wp.launch(count, dim=self.n, inputs=[flag, ctx, x, self.cell_of, self.counts], device=dev)
        for k in range(1, len(self.sizes)):
            wp.launch(block_sum, dim=self.sizes[k], inputs=[flag, self.sums[k - 1], self.sizes[k - 1], B,
                                                            self.sums[k]], device=dev)
        top = len(self.sizes) - 1  # one block: scanned by one thread from offset 0
        wp.launch(block_scan, dim=1, inputs=[flag, self.sums[top], self.sizes[top], self.sizes[top] + 1,
                                             self._top, self.offsets[top]], device=dev)
        for k in range(top, 0, -1):
            wp.launch(block_scan, dim=self.sizes[k], inputs=[flag, self.sums[k - 1], self.sizes[k - 1], B,
                                                             self.offsets[k], self.offsets[k - 1]], device=dev)
        wp.launch(scatter, dim=self.n, inputs=[flag, self.cell_of, self.cell_start, self.counts, self.cell_ids],
                  device=dev)
        wp.launch(order_cells, dim=self.ncell, inputs=[flag, self.cell_start, self.cell_ids], device=dev)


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


class ListDoesNotFit(InputError):
    """The neighbour list of this set would not fit (int32 slot indices, or the device's free memory)."""


class NeighbourGrid:
    """A cell grid sized for one particle set and one search radius, with its loop context. With a skin > 0 the
    passes iterate a neighbour list; where that list would not fit (2^29 particles or more, or more than half of the
    device's free memory) the grid is built without one and queried instead (the same pairs), ``list_fallback``
    says why and a warning is issued."""

    def __init__(self, positions_wp, dim: int, radius: float, support: float, box, periodic, dtype: str,
                 device: str, extent=None, skin: float = 0.0, capacity_factor: float = LIST_CAPACITY_FACTOR):
        try:
            self._setup(positions_wp, dim, radius, support, box, periodic, dtype, device, extent, skin,
                        capacity_factor)
            self.list_fallback = None
        except ListDoesNotFit as e:
            self.__dict__.clear()  # nothing of the list stays allocated
            self._setup(positions_wp, dim, radius, support, box, periodic, dtype, device, extent, 0.0,
                        capacity_factor)
            self.list_fallback = f"{e}; the grid is queried instead (the same pairs, without the list's speed-up)"
            warnings.warn(self.list_fallback, stacklevel=2)

    def _setup(self, positions_wp, dim, radius, support, box, periodic, dtype, device, extent, skin,
               capacity_factor) -> None:
        self.dim = dim
        self.dtype = dtype
        self.device = device
        self.periodic = tuple(periodic)
        self.radius = float(radius)
        self.skin = float(skin)
        if not self.skin >= 0.0:
            raise InputError(f"neighbour list skin {skin!r} must be >= 0 (a fraction of the search radius; 0: no "
                             f"list)")
        self.listed = self.skin > 0.0
        T, vec, _ = warp_types(dtype)
        radius = self.radius * (1.0 + self.skin)  # the cells (and the periodic check) cover the list's radius
        n = positions_wp.shape[0]
        cell = np.ones(3)
        dims = [1, 1, 1]
        lengths = np.ones(3)
        if extent is None:
            p = positions_wp.numpy()
            extent = np.stack([p[:, :dim].min(axis=0), p[:, :dim].max(axis=0)], axis=1)
        bounded = []
        div = max(1, int(CELL_DIVISIONS))
        self.divisions = div
        for a in range(dim):
            if self.periodic[a]:
                L = float(box[a][1] - box[a][0])
                if not L > 2.0 * self.radius:
                    raise InputError(
                        f"periodic axis {a}: box length {L:.6g} must exceed twice the kernel support "
                        f"(2 R h_max = {2 * self.radius:.6g}) for the minimum image to be unique; use a larger box "
                        f"or a smaller h")
                if not L > 2.0 * radius:  # long enough for the grid, not for the list's radius: the grid
                    raise ListDoesNotFit(f"neighbour list: periodic axis {a} of length {L:.6g} is not longer than "
                                         f"twice the list's radius R h_max (1 + skin) = {2 * radius:.6g} (the "
                                         f"minimum image would not be unique)")
                lengths[a] = L
                dims[a] = max(1, int(math.floor(L / radius)))
                if div > 1 and int(math.floor(L * div / radius)) >= 2 * div + 1:
                    dims[a] = int(math.floor(L * div / radius))
                cell[a] = L / dims[a]
            else:
                cell[a] = radius / div
                bounded.append(a)
        # bounded axes: enough cells to cover the extent plus one padding cell each side
        while True:
            for a in bounded:
                lo, hi = extent[a]
                dims[a] = int(math.floor(hi / cell[a]) - math.floor(lo / cell[a])) + 3
            if int(np.prod(dims)) <= max(MAX_CELLS, 8 * n) or not bounded:
                break
            for a in bounded:
                cell[a] *= 2.0
        self.dims = tuple(int(d) for d in dims)
        self.cell = cell
        self.cells = CellGrid(n, int(np.prod(self.dims)), dtype, device)
        self._always = wp.ones(1, dtype=wp.int32, device=device)  # the build's gate where it runs every time
        ctx = neighbour_context(dtype)()
        ctx.cell_start = self.cells.cell_start
        ctx.cell_ids = self.cells.cell_ids
        ctx.dims = wp.vec3i(*self.dims)
        ctx.inv_cell = vec(*(1.0 / cell))
        # with a list the grid is rebuilt only with the list (below): its points may then have moved by up to
        # skin r / 2 since, so a query (a row over the list's capacity) reaches that much farther
        reach = self.radius * (1.0 + 0.5 * self.skin)
        ctx.query_radius = T(max(reach / cell[a] for a in range(dim)))
        ctx.box_len = vec(*lengths)
        ctx.support = T(support)
        # no list: one-element placeholders (a struct's arrays must be arrays: a wp.Tape walks them for adjoints)
        ctx.count = wp.zeros(1, dtype=wp.int32, device=device)
        ctx.nbr = wp.zeros((1, 1), dtype=wp.int32, device=device)
        ctx.cap = 0
        self.context = ctx
        self.n = n
        self.row_split = n  # rows at or above it list only the particles below it (restrict_rows; n: none)
        if self.listed:
            self._make_list(positions_wp, T(max(radius / cell[a] for a in range(dim))), radius, capacity_factor)

    # ------------------------------------------------------------------ the neighbour list (skin > 0)
    #
    # Every j with |x_i - x_j| < (1 + skin) r at the list's build, r = R h_max the search radius: while no particle
    # has moved by more than skin r / 2 since, every pair with r_ij < r is in it. build() checks that on the device
    # each step (minimum image) and refills the list only when it fails (a flag read by the fill kernel: no host
    # synchronisation, nothing the host must know); CellOrder.apply() invalidates it (the slots move). The loop
    # still tests r_ij < R max(h_i, h_j) for every listed j, so the pairs are those of the grid query; only their
    # summation order differs (the list's order is the query's at the build). A row longer than the capacity
    # (set from the densest row at set-up times capacity_factor) is not stored: that particle queries the grid,
    # so the capacity only affects speed. The grid itself is rebuilt only with the list, grid and fill skipped
    # together while the flag is down (launch.when: on the CPU a sub-plan of the recorded step that its replay
    # runs after reading the flag; the grid's build was ~15 % of a listed CPU step, the idle fill's hand-off to a
    # second thread another ~5 %): between refills the grid's points are where the list was filled, within skin
    # r / 2 of where they are, and its queries reach that much farther (query_radius). On CUDA the build's and
    # the fill's kernels are launched every step and return at once while the flag is down (or, with
    # WARP_SPH_CUDA_CONDITIONAL=1, sit in a conditional node of the captured chunk).

    def _make_list(self, positions_wp, fill_query_radius, list_radius: float, capacity_factor: float) -> None:
        T, vec, _ = warp_types(self.dtype)
        n, device = self.n, self.device
        self._list_k = list_kernels(self.dtype, self.periodic)
        self._fill_query = fill_query_radius
        self._list_r2 = T(list_radius * list_radius)
        self._half_skin2 = T((0.5 * self.skin * self.radius) ** 2)
        self._x_ref = wp.zeros(n, dtype=vec, device=device)
        self._stale = wp.ones(1, dtype=wp.int32, device=device)
        self.rebuilds = wp.zeros(1, dtype=wp.int32, device=device)  # list refills since set-up (device counter)
        ctx = self.context
        ctx.count = wp.zeros(n, dtype=wp.int32, device=device)
        self._build_grid(positions_wp)
        self._fill(positions_wp)  # counts only (cap 0), to size the rows
        densest = int(ctx.count.numpy().max()) if n else 0
        cap = max(1, int(math.ceil(capacity_factor * densest)) + 4)
        if max(n, cap) >= LIST_MAX_AXIS:
            raise ListDoesNotFit(f"neighbour list: {n} particles x {cap} slots per row exceed the int32 indexing "
                                 f"of the list (pass neighbour_skin=0 to ask for grid queries)")
        free = free_memory(device)
        if free is not None and 4 * n * cap > 0.5 * free:
            raise ListDoesNotFit(f"neighbour list: {n} particles x {cap} slots per row take {4 * n * cap / 2**30:.1f} "
                                 f"GiB, more than half of the {free / 2**30:.1f} GiB free on "
                                 f"{wp.get_device(device).name} (pass neighbour_skin=0 to ask for grid queries)")
        ctx.cap = cap
        # CUDA: slot k of consecutive particles contiguous (coalesced); CPU: a particle's row contiguous
        if wp.get_device(device).is_cuda:
            ctx.nbr = wp.zeros((cap, max(1, n)), dtype=wp.int32, device=device)
        else:
            ctx.nbr = wp.zeros((max(1, n), cap), dtype=wp.int32, device=device).transpose()
        self._fill_at(positions_wp)

    def _fill(self, positions_wp) -> None:
        from .launch import launch_gather  # (launch imports this module)

        # interleaved pieces: the fill's work (the fluid's rows) sits in part of the grid's point order
        launch_gather(self._list_k[1], self.n, [self.context, positions_wp, self._fill_query, self._list_r2,
                                                self._x_ref, self._stale, self.row_split], self.device,
                      interleave=FILL_INTERLEAVE)

    def _fill_at(self, positions_wp) -> None:
        """The grid of these positions and every row filled from them, the flag left down (set-up, restore)."""
        self._build_grid(positions_wp)
        self.invalidate()
        self._fill(positions_wp)
        self._stale.zero_()

    def restrict_rows(self, split: int) -> None:
        """With a list: the rows of the particles at or above ``split`` keep only the neighbours below it (a
        solver's walls, sorted behind the fluid, whose rows only the wall pass reads, and only for their fluid
        neighbours: most wall rows are then empty). A pass over those rows must say it reads only such
        neighbours (GatherKernel.below_split_only; others are refused at launch). The list is refilled at the next
        build. Without a list: nothing (grid queries find every neighbour)."""
        if self.listed and int(split) != self.row_split:
            self.row_split = int(split)
            self.invalidate()

    def list_state(self) -> dict:
        """The list's part of a run's state (checkpointed and kept with the last good state): the positions it was
        filled at. Empty without a list."""
        return {"neighbour_list_x_ref": self._x_ref} if self.listed else {}

    def refill_at_reference(self) -> None:
        """After a restore: the list as it was filled, rebuilt from its reference positions (the grid of those
        positions, then a fill from them: the same rows in the same order as the run that wrote the state), so
        that a restart continues bit for bit (the grid, too, is the one the run had: built where the list was
        filled)."""
        if self.listed:
            self._fill_at(self._x_ref)

    def invalidate(self) -> None:
        """The slots were permuted (or the positions moved arbitrarily): refill the list at the next build."""
        if self.listed:
            wp.launch(self._list_k[3], dim=1, inputs=[self._stale], device=self.device)

    def list_summary(self):
        """The list's skin (fraction of the search radius), row capacity, refills since set-up and rows over
        capacity now (these query the grid); None without a list, {"skin": 0.0, "fallback": why} where the list
        asked for did not fit. Reads the device."""
        if not self.listed:
            return {"skin": 0.0, "fallback": self.list_fallback} if self.list_fallback else None
        count = self.context.count.numpy()
        return {"skin": self.skin, "capacity": int(self.context.cap), "rebuilds": int(self.rebuilds.numpy()[0]),
                "rows_over_capacity": int((count > self.context.cap).sum())}

    def _build_grid(self, positions_wp, flag=None) -> None:
        """The cells of these positions; with a flag, only where flag[0] != 0 (on the device: no host read)."""
        self.cells.build(self._always if flag is None else flag, self.context, positions_wp)

    def build(self, positions_wp) -> None:
        """(Re)build the cell lists for the current positions; with a skin, refill the neighbour list and rebuild
        the grid only where a particle has moved by more than half of it (no host synchronisation)."""
        if not self.listed:
            self._build_grid(positions_wp)
            return
        check, _, reset, _ = self._list_k
        wp.launch(check, dim=self.n, inputs=[positions_wp, self._x_ref, self.context.box_len, self._half_skin2,
                                             self._stale], device=self.device)
        from .launch import when

        when(self._stale, lambda: self._refill(positions_wp))  # only when stale (the fill gates itself too)
        wp.launch(reset, dim=1, inputs=[self._stale, self.rebuilds], device=self.device)

    def _refill(self, positions_wp) -> None:
        self._build_grid(positions_wp, self._stale)
        self._fill(positions_wp)


@functools.cache
def list_kernels(dtype: str, periodic: tuple):
    """(check, fill, reset, invalidate): the neighbour list's device side (see NeighbourGrid). check raises the
    stale flag where a particle has moved by more than half the skin since the list was filled (minimum image);
    fill rewrites every row when the flag is up (and returns at once when it is not): the j != i within the
    list radius, in query order, count[i] the row's length whether or not it fitted; reset lowers the flag and
    counts the refill."""
    T, vec, _ = warp_types(dtype)
    ctx_t = neighbour_context(dtype)
    separation = separation_func(dtype, periodic)
    _, cell_range, row_span = cell_funcs(dtype)

    @wp.kernel(enable_backward=False, module="unique")
    def list_check(x: wp.array(dtype=vec), x_ref: wp.array(dtype=vec), box_len: vec, half_skin2: T,
                   stale: wp.array(dtype=wp.int32)):
        i = wp.tid()
        d = separation(x[i], x_ref[i], box_len)
        if wp.dot(d, d) > half_skin2:
            stale[0] = 1

    @wp.kernel(enable_backward=False, module="unique")
    def list_fill(ctx: ctx_t, x: wp.array(dtype=vec), query_radius: T, list_r2: T, x_ref: wp.array(dtype=vec),
                  stale: wp.array(dtype=wp.int32), split: int):
        t = wp.tid() + ctx.offset  # (a piece of a launch split over CPU threads starts at ctx.offset)
        if stale[0] == 0:
            return
        i = ctx.cell_ids[t]
        xi = x[i]
        k = int(0)
        own = i >= split  # such a row keeps only the j below the split
        dims = ctx.dims
        cell_start = ctx.cell_start
        cell_ids = ctx.cell_ids
        lo, hi = cell_range(dims, wp.cw_mul(xi, ctx.inv_cell), query_radius)
        for cz in range(lo[2], hi[2] + 1):
            for cy in range(lo[1], hi[1] + 1):
                b0, e0, b1, e1 = row_span(dims, cell_start, lo[0], hi[0], cy, cz)
                for s in range(b0, e0 + e1 - b1):
                    j = cell_ids[wp.where(s < e0, s, s - e0 + b1)]
                    if j != i and not (own and j >= split):
                        d = separation(xi, x[j], ctx.box_len)
                        if wp.dot(d, d) < list_r2:
                            if k < ctx.cap:
                                ctx.nbr[k, i] = j
                            k += 1
        ctx.count[i] = k
        x_ref[i] = xi

    @wp.kernel(enable_backward=False, module="unique")
    def list_reset(stale: wp.array(dtype=wp.int32), rebuilds: wp.array(dtype=wp.int32)):
        if stale[0] != 0:
            rebuilds[0] = rebuilds[0] + 1
        stale[0] = 0

    @wp.kernel(enable_backward=False, module="unique")
    def list_invalidate(stale: wp.array(dtype=wp.int32)):
        stale[0] = 1

    return list_check, list_fill, list_reset, list_invalidate


# ------------------------------------------------------------------------------------ the cell order


@functools.cache
def cell_key_kernel(dtype: str):
    """key[i] = group << 30 | the linear index of i's grid cell (cell_funcs' numbering: x fastest, then y,
    then z, wrapped modulo the grid dimensions), group = 0 for i < split and 1 after; value[i] = i."""
    T, vec, _ = warp_types(dtype)
    ctx_t = neighbour_context(dtype)
    point_cell, _, _ = cell_funcs(dtype)

    @wp.kernel(enable_backward=False, module="unique")
    def cell_key(ctx: ctx_t, x: wp.array(dtype=vec), split: int, keys: wp.array(dtype=wp.int32),
                 values: wp.array(dtype=wp.int32)):
        i = wp.tid()
        key = point_cell(ctx.dims, ctx.inv_cell, x[i])
        if i >= split:
            key += 1 << 30
        keys[i] = key
        values[i] = i

    return cell_key


@functools.cache
def permute_kernel(dtype: str, kind: str):
    """dst[k] = src[perm[k]] for one element kind: "scalar" (dtype), "vec" (vec3), "mat" (mat33), "int" (int32)."""
    T, vec, mat = warp_types(dtype)
    E = {"scalar": T, "vec": vec, "mat": mat, "int": wp.int32}[kind]

    @wp.kernel(enable_backward=False, module="unique")
    def permute(src: wp.array(dtype=E), perm: wp.array(dtype=wp.int32), dst: wp.array(dtype=E)):
        k = wp.tid()
        dst[k] = src[perm[k]]

    return permute


class CellOrder:
    """Keeps a particle set physically sorted by grid cell: slot k holds particle ``order[k]``.

    ``apply()`` sorts the slots by (group, cell) — group 0 the particles below ``split`` (the fluid), 1 the rest
    (walls, which then stay behind the fluid) — with Warp's stable radix sort and permutes every registered
    array in place (through one scratch array per element kind), so that graphs and closures holding the arrays
    stay valid. All device work, no host synchronisation; the scratch is allocated once. Kernels launched over
    a sorted set take thread t as slot t (``ordered=True`` in the gather builder): consecutive threads then read
    neighbouring particles, which is what makes a gather coalesce on a GPU. Between sorts particles drift
    from their cells; the order only affects speed and the summation order, never which pairs interact.
    """

    def __init__(self, grid: NeighbourGrid, arrays: dict, split: int | None = None):
        self.grid = grid
        self.n = grid.n
        self.split = self.n if split is None else int(split)
        self.device = grid.device
        self.arrays = {}
        for name, (a, kind) in arrays.items():
            if a.shape[0] != self.n:
                raise ValueError(f"CellOrder: array {name!r} has {a.shape[0]} rows, the set {self.n}")
            self.arrays[name] = (a, kind)
        self.order = wp.array(np.arange(self.n, dtype=np.int32), dtype=wp.int32, device=self.device)
        self.arrays["order"] = (self.order, "int")
        self._keys = wp.zeros(2 * self.n, dtype=wp.int32, device=self.device)
        self._perm = wp.zeros(2 * self.n, dtype=wp.int32, device=self.device)
        T, vec, mat = warp_types(grid.dtype)
        elem = {"scalar": T, "vec": vec, "mat": mat, "int": wp.int32}
        self._scratch = {kind: wp.empty(self.n, dtype=elem[kind], device=self.device)
                         for kind in {k for _, k in self.arrays.values()}}
        ncell = int(np.prod(grid.dims))
        self._end_bit = 31 if self.split < self.n else max(1, int(ncell - 1).bit_length())
        self.sorts = 0

    def apply(self, x) -> None:
        """Sort by the cells of the positions x (a registered array or one in the same slot order)."""
        wp.launch(cell_key_kernel(self.grid.dtype), dim=self.n,
                  inputs=[self.grid.context, x, self.split, self._keys, self._perm], device=self.device)
        wp.utils.radix_sort_pairs(self._keys, self._perm, self.n, end_bit=self._end_bit)
        perm = self._perm[: self.n]
        for a, kind in self.arrays.values():
            s = self._scratch[kind]
            wp.launch(permute_kernel(self.grid.dtype, kind), dim=self.n, inputs=[a, perm, s], device=self.device)
            wp.copy(a, s)
        self.grid.invalidate()  # a neighbour list names slots: refill it at the next build
        self.sorts += 1

    def order_numpy(self) -> np.ndarray:
        return self.order.numpy().astype(np.int64)

    def to_user(self, a: np.ndarray, order: np.ndarray | None = None) -> np.ndarray:
        """Rows in slot order -> rows in the user's particle order (the first len(a) slots)."""
        order = self.order_numpy() if order is None else order
        m = a.shape[0]
        out = np.empty_like(a)
        out[order[:m]] = a
        return out

    def to_internal(self, a: np.ndarray, order: np.ndarray | None = None) -> np.ndarray:
        """Rows in the user's particle order -> rows in slot order."""
        order = self.order_numpy() if order is None else order
        return a[order[: a.shape[0]]]
