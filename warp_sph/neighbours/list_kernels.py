# NOTE: no `from __future__ import annotations` here: Warp must evaluate kernel annotations.
"""The neighbour list's device side (:class:`~warp_sph.neighbours.nlist.NeighbourGrid`): the staleness check, the
fill, the flag's reset and invalidation, and a chunked HashGrid's drift bound."""

import functools

import warp as wp

from ..base.types import warp_types
from .grid import cell_funcs, neighbour_context, particle_index_func, separation_func


@functools.cache
def list_kernels(dtype: str, periodic: tuple, hashgrid: bool = False):
    """(check, fill, reset, invalidate, drift, remember): the neighbour list's device side (see NeighbourGrid).
    check raises the stale flag where a particle has moved by more than half the skin since the list was filled
    (minimum image); fill rewrites every row when the flag is up (and returns at once when it is not): the j != i
    within the list radius, in query order, count[i] the row's length whether or not it fitted; reset lowers the
    flag and counts the refill; drift bounds the displacement since a chunked HashGrid's build; remember keeps, at
    a fill, the grid positions and drift it read (for bit-identical restores)."""
    T, vec, _ = warp_types(dtype)
    ctx_t = neighbour_context(dtype)
    separation = separation_func(dtype, periodic)
    _, cell_range, row_span = cell_funcs(dtype)
    index = particle_index_func(dtype, False, hashgrid)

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
        if stale[0] == 0:
            return
        i = index(ctx, wp.tid(), 0)  # (a piece of a launch split over CPU threads starts at ctx.offset)
        xi = x[i]
        k = int(0)
        own = i >= split  # such a row keeps only the j below the split
        if wp.static(hashgrid):
            for j in wp.hash_grid_query(ctx.grid, wp.cw_mul(xi, ctx.inv_cell),
                                        query_radius + T(ctx.drift[0]) * ctx.drift_quantum):
                if j != i and not (own and j >= split):
                    d = separation(xi, x[j], ctx.box_len)
                    if wp.dot(d, d) < list_r2:
                        if k < ctx.cap:
                            ctx.nbr[k, i] = j
                        k += 1
        if wp.static(not hashgrid):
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

    @wp.kernel(enable_backward=False, module="unique")
    def grid_drift(x: wp.array(dtype=vec), x_grid: wp.array(dtype=vec), box_len: vec, inv_quantum: T,
                   drift: wp.array(dtype=wp.int32)):
        # the largest displacement since the HashGrid's build, in quanta rounded up (an integer atomic: the
        # maximum does not depend on the order; a NaN or a huge jump saturates the bound)
        i = wp.tid()
        d = separation(x[i], x_grid[i], box_len)
        q = wp.sqrt(wp.dot(d, d)) * inv_quantum
        if not (q < T(1.0e9)):
            q = T(1.0e9)
        wp.atomic_max(drift, 0, int(q) + 1)

    @wp.kernel(enable_backward=False, module="unique")
    def remember_fill(stale: wp.array(dtype=wp.int32), x_grid: wp.array(dtype=vec), drift: wp.array(dtype=wp.int32),
                      x_fill_grid: wp.array(dtype=vec), drift_fill: wp.array(dtype=wp.int32)):
        # at a fill (stale): the grid it reads, so that a restore refills the same rows in the same order
        i = wp.tid()
        if stale[0] == 0:
            return
        x_fill_grid[i] = x_grid[i]
        if i == 0:
            drift_fill[0] = drift[0]

    return list_check, list_fill, list_reset, list_invalidate, grid_drift, remember_fill
