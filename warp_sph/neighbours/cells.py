# NOTE: no `from __future__ import annotations` here: Warp must evaluate kernel annotations.
"""Search "cells": the library's own cell grid, a counting sort in Warp kernels gated by a device flag (see
:mod:`.grid` for the layout it shares with Warp's HashGrid)."""

import functools

import numpy as np
import warp as wp

from ..base.types import warp_types
from .grid import SCAN_BLOCK, cell_funcs, neighbour_context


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
