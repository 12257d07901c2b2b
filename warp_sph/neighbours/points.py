# NOTE: no `from __future__ import annotations` here: Warp must evaluate kernel annotations.
"""Queries at points that are not particles (pressure probes): :func:`point_gather_kernel`, the gather builder's
sibling (:mod:`.gather`)."""

import functools

import warp as wp

from ..base.types import warp_types
from .gather import _accept_all, _uses_hashgrid, pair_maker
from .grid import cell_funcs, neighbour_context, separation_func


class PointGatherKernel:
    """A point-query kernel (one variant per neighbour search, built on first use) and how to launch it (one plain
    launch: a query has few points)."""

    def __init__(self, make, name: str):
        self._make, self.name = make, name  # make(hashgrid) -> wp.Kernel
        self._built: dict = {}

    def kernel_for(self, hashgrid: bool = True):
        """The Warp kernel of one neighbour search."""
        if hashgrid not in self._built:
            self._built[hashgrid] = self._make(bool(hashgrid))
        return self._built[hashgrid]

    @property
    def kernel(self):
        """The variant of the default search."""
        return self.kernel_for()

    @property
    def module(self):
        """The module of :attr:`kernel`."""
        return self.kernel.module

    def for_grid(self, grid):
        """The Warp kernel a query on this grid runs."""
        return self.kernel_for(_uses_hashgrid(grid))

    def launch(self, grid, points, x, h, args, device=None) -> None:
        """Query the grid's particles (positions x, smoothing lengths h) at every point of ``points``."""
        if points.shape[0]:
            wp.launch(self.for_grid(grid), dim=points.shape[0], inputs=[grid.context, points, x, h, args],
                      device=device or grid.device)


def point_gather_kernel(name: str, dtype: str, periodic: tuple, args_t, init, pair, finish,
                        candidate=None) -> PointGatherKernel:
    """The neighbour loop of a query at points that are not particles: thread k gathers over the particles j whose
    support reaches the point x_k (r_kj < R h_j; minimum image on the periodic axes), walking the grid's cells
    as :func:`gather_kernel` does:

        acc = init(args, k)                 per point k
        acc = pair(args, p, acc)            per particle in reach, p = Pair(k, j, x_kj, r2, r, 0, h_j)
        finish(args, k, acc)                per point

    and optionally ``candidate(args, k, j) -> bool`` before the distance test. The kernel's arguments are
    ``(ctx, points, x, h, args)``; it reads the grid (its HashGrid or its own cells), not a neighbour list (which
    holds particles' rows)."""
    return PointGatherKernel(functools.partial(_build_point_gather, name, dtype, tuple(periodic), args_t, init,
                                               pair, finish, candidate), name)


def _build_point_gather(name, dtype, periodic, args_t, init, pair, finish, candidate, hashgrid):
    T, vec, _ = warp_types(dtype)
    ctx_t = neighbour_context(dtype)
    separation = separation_func(dtype, periodic)
    _, cell_range, row_span = cell_funcs(dtype)
    make_pair = pair_maker(dtype)
    filtered = candidate is not None
    accept = candidate if filtered else _accept_all

    def point_gather(ctx: ctx_t, points: wp.array(dtype=vec), x: wp.array(dtype=vec), h: wp.array(dtype=T),
                     args: args_t):
        k = wp.tid()
        xp = points[k]
        acc = init(args, k)
        box_len = ctx.box_len
        support = ctx.support
        if wp.static(hashgrid):
            for j in wp.hash_grid_query(ctx.grid, wp.cw_mul(xp, ctx.inv_cell),
                                        ctx.query_radius + T(ctx.drift[0]) * ctx.drift_quantum):
                if wp.static(filtered):
                    if not accept(args, k, j):
                        continue
                hj = h[j]
                xkj = separation(xp, x[j], box_len)
                r2 = wp.dot(xkj, xkj)
                rc = support * hj
                if r2 >= rc * rc:
                    continue
                acc = pair(args, make_pair(k, j, xkj, r2, T(0.0), hj), acc)
        if wp.static(not hashgrid):
            dims = ctx.dims
            cell_start = ctx.cell_start
            cell_ids = ctx.cell_ids
            lo, hi_c = cell_range(dims, wp.cw_mul(xp, ctx.inv_cell), ctx.query_radius)
            for cz in range(lo[2], hi_c[2] + 1):
                for cy in range(lo[1], hi_c[1] + 1):
                    b0, e0, b1, e1 = row_span(dims, cell_start, lo[0], hi_c[0], cy, cz)
                    for s in range(b0, e0 + e1 - b1):
                        j = cell_ids[wp.where(s < e0, s, s - e0 + b1)]
                        if wp.static(filtered):
                            if not accept(args, k, j):
                                continue
                        hj = h[j]
                        xkj = separation(xp, x[j], box_len)
                        r2 = wp.dot(xkj, xkj)
                        rc = support * hj
                        if r2 >= rc * rc:
                            continue
                        acc = pair(args, make_pair(k, j, xkj, r2, T(0.0), hj), acc)
        finish(args, k, acc)

    point_gather.__name__ = point_gather.__qualname__ = "point_gather_" + ("hash_" if hashgrid else "") + name
    return wp.kernel(point_gather, enable_backward=False, module="unique")
