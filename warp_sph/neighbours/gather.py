# NOTE: no `from __future__ import annotations` here: Warp must evaluate kernel annotations.
"""The one gather-kernel builder: every neighbour loop of the library is a call to :func:`gather_kernel` (a pass
over particles) or :func:`point_gather_kernel` (a query at points that are not particles: pressure probes); the
neighbour list's fill (:mod:`.nlist`) walks the same cells to write the list itself.

The builder owns the loop — the thread -> particle map (cell order), the walk over the grid's cells, the optional
candidate filter, the one neighbour test (minimum image, r < R max(h_i, h_j)), the launch offset of split CPU
launches — and takes the pass's physics as three ``wp.func``s and a struct of its arrays:

    acc = init(args, i)                 per particle i, before its neighbours (load what the pairs read of i)
    acc = pair(args, p, acc)            per interacting pair, p = Pair(i, j, x_ij, r2, r, h_i, h_j)
    finish(args, i, acc)                per particle, after its neighbours (write the outputs of i only)

and optionally ``candidate(args, i, j) -> bool``, a cheap filter applied before the distance test. ``acc`` is
any Warp value or struct. Loops are gather-style (no atomics: particle i writes only its own outputs), so a
launch can be split over CPU threads and replayed in a graph. The kernel's arguments are
``(ctx, first, last, x, h, args)``: particles first <= i < last are processed (ordered: the threads are slots
first..last-1 of a set sorted by cell; unordered: the grid's cell-sorted point ids, filtered to the range).
"""

import functools
from typing import Any

import numpy as np
import warp as wp

from ..base.launch import launch_gather
from ..base.types import warp_types
from .grid import cell_funcs, neighbour_context, neighbour_test_func, particle_index_func, shifted_context


@functools.cache
def pair_geometry(dtype: str):
    """The pair the builder hands to a pass: indices, x_ij = x_i - x_j (minimum image), r^2, r, h_i, h_j."""
    T, vec, _ = warp_types(dtype)

    @wp.struct
    class Pair:
        i: int
        j: int
        x_ij: vec
        r2: T
        r: T
        h_i: T
        h_j: T

    return Pair


@functools.cache
def pair_maker(dtype: str):
    """make_pair(i, j, x_ij, r2, h_i, h_j) -> Pair (r = sqrt(r2)): the builder's one construction of a pair."""
    T, vec, _ = warp_types(dtype)
    Pair = pair_geometry(dtype)

    @wp.func
    def make_pair(i: int, j: int, xij: vec, r2: T, hi: T, hj: T):
        p = Pair()
        p.i = i
        p.j = j
        p.x_ij = xij
        p.r2 = r2
        p.r = wp.sqrt(r2)
        p.h_i = hi
        p.h_j = hj
        return p

    return make_pair


def _uses_hashgrid(grid) -> bool:
    return getattr(grid, "search", "cells") == "hashgrid"


class GatherKernel:
    """A gather kernel and how to launch it: Warp kernels per way of finding the candidates — the neighbour search
    of the grid (its HashGrid or its own cells) and, for forward kernels, whether it iterates the grid's neighbour
    list — each built and memoised on first use, so a scene compiles only the variants it launches.

    A pass through a list is one kernel with the own cells (a row over the list's capacity walks them inline) and
    two with the HashGrid: the list's rows, then the rows over capacity by a grid query (a HashGrid query inlined
    in the listed kernel cost a 4 M listed pass 13 % on an H100, bench/README.md, though it never ran)."""

    def __init__(self, make, ordered: bool, name: str, differentiable: bool = False):
        self._make = make  # (mode, hashgrid) -> wp.Kernel, mode "walk", "listed" or "overflow"
        self._built: dict = {}
        self.ordered, self.name, self.differentiable = ordered, name, differentiable
        #: its candidate filter drops every j at or above the grid's row split (the wall pass's fluid-only filter):
        #: it may run over rows whose list keeps only those neighbours (NeighbourGrid.restrict_rows)
        self.below_split_only = False

    def _kernel(self, mode: str, hashgrid: bool):
        key = (mode, bool(hashgrid))
        if key not in self._built:
            self._built[key] = self._make(*key)
        return self._built[key]

    def kernels_for(self, listed: bool = False, hashgrid: bool = True) -> list:
        """The Warp kernels of one variant, launched in this order (differentiable kernels have no listed one:
        they query the grid)."""
        if not listed or self.differentiable:
            return [self._kernel("walk", hashgrid)]
        return [self._kernel("listed", hashgrid)] + ([self._kernel("overflow", True)] if hashgrid else [])

    def for_grid(self, grid) -> list:
        """The Warp kernels a pass over this grid runs (its search, through its list where it has one)."""
        return self.kernels_for(bool(getattr(grid, "listed", False)), _uses_hashgrid(grid))

    @property
    def kernel(self):
        """The variant of the default search without a list."""
        return self.kernels_for()[0]

    @property
    def module(self):
        """The module of :attr:`kernel`."""
        return self.kernel.module

    def launch(self, grid, x, h, args, rows=None, device=None) -> None:
        """Run the pass over particles rows = (first, last) (default: all of the grid's set), through the grid's
        neighbour list where it has one. A differentiable kernel runs as one plain launch, so that a ``wp.Tape``
        records it (pre-packed split launches are not recorded, and the adjoint's scatter into dL/dx_j is not
        thread-safe on the CPU)."""
        first, last = rows if rows is not None else (0, grid.n)
        if last <= first:
            return
        split = getattr(grid, "row_split", grid.n)
        if last > split and not self.below_split_only:
            raise RuntimeError(f"pass {self.name!r} runs over rows {first}..{last} of a neighbour list whose rows "
                               f"from {split} keep only the particles below {split} (restrict_rows); only a pass "
                               f"whose candidates are those (below_split_only) may read them")
        dim = last - first if self.ordered else grid.n
        inputs = [grid.context, first, last, x, h, args]
        for kernel in self.for_grid(grid):
            if self.differentiable:
                wp.launch(kernel, dim=dim, inputs=inputs, device=device or grid.device)
            else:
                launch_gather(kernel, dim, inputs, device or grid.device, shifted_context)


@wp.func
def _accept_all(args: Any, i: int, j: int):
    return True


@functools.cache
def neighbour_test_ad_func(dtype: str, periodic: tuple):
    """The neighbour test of the backward variants: the same pairs and the same x_ij (bit for bit) as
    :func:`~warp_sph.neighbours.neighbour_test_func`, with the minimum image written as one vector expression.
    Warp's adjoint of an in-place component store (d[a] = d[a] - L round(d[a] / L)) keeps the old component's
    adjoint as well as passing it on, which doubles dL/dx along periodic axes; this form has none."""
    T, vec, _ = warp_types(dtype)
    per = tuple(periodic) + (False,) * (3 - len(periodic))
    mask = vec(*[T(1.0) if a else T(0.0) for a in per])
    keep = vec(*[T(0.0) if a else T(1.0) for a in per])

    @wp.func
    def neighbour_test_ad(box_len: vec, support: T, i: int, j: int, xi: vec, hi: T, xj: vec, hj: T):
        d = xi - xj
        if wp.static(any(per)):
            box = wp.cw_mul(mask, box_len) + keep  # 1 on bounded axes: no division by an unused length
            s = wp.cw_div(d, box)
            d = d - wp.cw_mul(mask, wp.cw_mul(box, vec(wp.round(s[0]), wp.round(s[1]), wp.round(s[2]))))
        r2 = wp.dot(d, d)
        rc = support * wp.max(hi, hj)
        return j != i and r2 < rc * rc, d, r2

    return neighbour_test_ad


def gather_kernel(name: str, dtype: str, periodic: tuple, ordered: bool, args_t, init, pair, finish,
                  candidate=None, differentiable: bool = False) -> GatherKernel:
    """Build the neighbour loop of one pass (see the module docstring). Callers memoise their pass factories;
    each kernel gets its own content-addressed module (``module="unique"``), so a scene compiles what it runs.

    differentiable: compile the adjoint too (``enable_backward=True``) and use the neighbour test written for
    Warp's autodiff; the pass's init / pair / finish must then be written for it too (no stores into components
    of struct fields, vectors or matrices: Warp drops or doubles their adjoints). The neighbour set itself is not
    differentiated: the backward pass replays the pairs of the forward one (the smoothing kernels vanish with
    their first derivatives at the support radius, so the result is differentiable across a change of pairs).

    The kernel's variants (:class:`~warp_sph.neighbours.gather.GatherKernel`) are built on first use: the candidates
    from the grid's HashGrid query or from its own cells, and, for a grid with a neighbour list, the rows of that list
    (a row that overflowed its capacity queries the grid); the same test in each, so the same pairs."""
    make = functools.partial(_build_gather, name, dtype, tuple(periodic), ordered, args_t, init, pair, finish,
                             candidate, differentiable)
    return GatherKernel(make, ordered, name, differentiable)


def _build_gather(name, dtype, periodic, ordered, args_t, init, pair, finish, candidate, differentiable, mode,
                  hashgrid):
    # mode "walk": every row by a grid query; "listed": the list's rows (with the own cells, a row over capacity
    # walks them inline; with the HashGrid such a row is skipped); "overflow": only the rows over capacity, by a
    # HashGrid query (the second kernel of a listed pass with the HashGrid)
    listed = mode == "listed"
    skip_overflow = listed and hashgrid
    overflow_only = mode == "overflow"
    T, vec, _ = warp_types(dtype)
    ctx_t = neighbour_context(dtype)
    test = (neighbour_test_ad_func if differentiable else neighbour_test_func)(dtype, periodic)
    index = particle_index_func(dtype, ordered, hashgrid)
    _, cell_range, row_span = cell_funcs(dtype)
    make_pair = pair_maker(dtype)
    filtered = candidate is not None
    accept = candidate if filtered else _accept_all

    @wp.func
    def accumulate(ctx: ctx_t, i: int, xi: vec, hi: T, x: wp.array(dtype=vec), h: wp.array(dtype=T), args: args_t):
        # init and the neighbour loop in a function that returns the accumulator (the backward kernel needs it:
        # Warp's adjoint does not re-run a dynamic loop of the kernel body before the adjoint of what follows it,
        # so a finish nonlinear in the accumulator would see its initial value; a function call is re-run whole;
        # the loop's own adjoint replays each pair and needs `pair` to pass the accumulator through linearly).
        # The candidate's test and pair are written out in each loop, not called as a function per candidate:
        # such a call copies the pass's argument struct per candidate where the compiler does not inline it
        # (measured: a float64 dam break 33 % slower).
        acc = init(args, i)
        box_len = ctx.box_len
        support = ctx.support
        if wp.static(listed):
            c = ctx.count[i]
            if c <= ctx.cap:
                for k in range(c):
                    j = ctx.nbr[k, i]
                    if wp.static(filtered):
                        if not accept(args, i, j):
                            continue
                    hj = h[j]
                    inside, xij, r2 = test(box_len, support, i, j, xi, hi, x[j], hj)
                    if not inside:
                        continue
                    acc = pair(args, make_pair(i, j, xij, r2, hi, hj), acc)
                return acc
        if wp.static(hashgrid and not skip_overflow):
            for j in wp.hash_grid_query(ctx.grid, wp.cw_mul(xi, ctx.inv_cell),
                                        ctx.query_radius + T(ctx.drift[0]) * ctx.drift_quantum):
                if wp.static(filtered):
                    if not accept(args, i, j):
                        continue
                hj = h[j]
                inside, xij, r2 = test(box_len, support, i, j, xi, hi, x[j], hj)
                if not inside:
                    continue
                acc = pair(args, make_pair(i, j, xij, r2, hi, hj), acc)
        if wp.static(not hashgrid):
            dims = ctx.dims
            cell_start = ctx.cell_start
            cell_ids = ctx.cell_ids
            lo, hi_c = cell_range(dims, wp.cw_mul(xi, ctx.inv_cell), ctx.query_radius)
            for cz in range(lo[2], hi_c[2] + 1):
                for cy in range(lo[1], hi_c[1] + 1):
                    b0, e0, b1, e1 = row_span(dims, cell_start, lo[0], hi_c[0], cy, cz)
                    for s in range(b0, e0 + e1 - b1):
                        j = cell_ids[wp.where(s < e0, s, s - e0 + b1)]
                        if wp.static(filtered):
                            if not accept(args, i, j):
                                continue
                        hj = h[j]
                        inside, xij, r2 = test(box_len, support, i, j, xi, hi, x[j], hj)
                        if not inside:
                            continue  # (not an if-block around the pair: the accumulator is then rebound always)
                        acc = pair(args, make_pair(i, j, xij, r2, hi, hj), acc)
        return acc

    def gather(ctx: ctx_t, first: int, last: int, x: wp.array(dtype=vec), h: wp.array(dtype=T), args: args_t):
        i = index(ctx, wp.tid(), first)
        if wp.static(not ordered):
            if i < first or i >= last:
                return
        if wp.static(skip_overflow):
            if ctx.count[i] > ctx.cap:
                return  # (the overflow kernel's row)
        if wp.static(overflow_only):
            if ctx.count[i] <= ctx.cap:
                return
        xi = x[i]
        hi = h[i]
        acc = accumulate(ctx, i, xi, hi, x, h, args)
        finish(args, i, acc)

    prefix = "gather_ad_" if differentiable else {"walk": "gather_", "listed": "gather_listed_",
                                                  "overflow": "gather_overflow_"}[mode]
    gather.__name__ = gather.__qualname__ = prefix + ("hash_" if hashgrid else "") + name
    return wp.kernel(gather, enable_backward=differentiable, module="unique")


@functools.cache
def _pair_list_pass(dtype: str, periodic: tuple, fill: bool):
    @wp.struct
    class Args:
        offset: wp.array(dtype=wp.int32)
        out: wp.array(dtype=wp.int32)

    @wp.func
    def init(a: Args, i: int):
        k = int(0)
        if wp.static(fill):
            k = a.offset[i]
        return k

    @wp.func
    def pair(a: Args, p: pair_geometry(dtype), k: int):
        if wp.static(fill):
            a.out[k] = p.j
        return k + 1

    @wp.func
    def finish(a: Args, i: int, k: int):
        if wp.static(not fill):
            a.out[i] = k

    return gather_kernel("pair_list" if fill else "pair_count", dtype, periodic, False, Args, init, pair, finish), Args


def pair_counts(grid, x, h, rows=None):
    """Per particle, the number of interacting neighbours (a Warp int32 array in the set's order); rows = (first,
    last): those rows only (the others 0)."""
    k, Args = _pair_list_pass(grid.dtype, grid.periodic, False)
    count = wp.zeros(grid.n, dtype=wp.int32, device=grid.device)
    a = Args()
    a.offset, a.out = count, count
    k.launch(grid, x, h, a, rows)
    return count


def pair_list(grid, x, h):
    """Every ordered pair (i, j), i != j, with r_ij < R max(h_i, h_j), as numpy arrays sorted by (i, j)."""
    c = pair_counts(grid, x, h).numpy().astype(np.int64)
    offset = np.concatenate([[0], np.cumsum(c)[:-1]]).astype(np.int32)
    total = int(c.sum())
    k, Args = _pair_list_pass(grid.dtype, grid.periodic, True)
    a = Args()
    a.offset = wp.array(offset, dtype=wp.int32, device=grid.device)
    a.out = wp.zeros(max(total, 1), dtype=wp.int32, device=grid.device)
    k.launch(grid, x, h, a)
    j = a.out.numpy()[:total].astype(np.int64)
    i = np.repeat(np.arange(grid.n), c)
    order = np.lexsort((j, i))
    return i[order], j[order]
