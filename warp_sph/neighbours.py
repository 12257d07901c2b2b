"""Neighbour search on ``wp.HashGrid``.

The grid works in scaled coordinates with unit cells: axis a is divided by its own cell width w_a, so
every axis can tile its box exactly. A periodic axis of length L gets n_a = floor(L / r) cells of
width L / n_a >= r; Warp's hash wraps cell coordinates modulo the grid dimension, so a query near one
face visits the cells of the opposite face and the minimum image (compiled into the loop per
periodic axis) gives the right separation. Bounded axes get cells of width >= r and one empty cell of
padding each side, so the wrap of the hash lands in empty cells. In 2-D the grid has one z layer (1-D:
one y and z layer). Pairs interact when r_ij < R max(h_i, h_j) (two-sided search for variable h).
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from . import factory
from .errors import InputError

MAX_CELLS = 1 << 24  # caps grid memory (8 bytes per cell); coarser cells only add candidates


class NeighbourGrid:
    """A HashGrid sized for one particle set and one search radius, with its loop context."""

    def __init__(self, positions_wp, dim: int, radius: float, support: float, box, periodic, dtype: str,
                 device: str, extent=None):
        self.dim = dim
        self.dtype = dtype
        self.device = device
        self.periodic = tuple(periodic)
        self.radius = float(radius)
        T, vec, _ = factory._types(dtype)
        n = positions_wp.shape[0]
        cell = np.ones(3)
        dims = [1, 1, 1]
        lengths = np.ones(3)
        if extent is None:
            p = positions_wp.numpy()
            extent = np.stack([p[:, :dim].min(axis=0), p[:, :dim].max(axis=0)], axis=1)
        bounded = []
        for a in range(dim):
            if self.periodic[a]:
                L = float(box[a][1] - box[a][0])
                if not L > 2.0 * radius:
                    raise InputError(
                        f"periodic axis {a}: box length {L:.6g} must exceed twice the kernel support "
                        f"(2 R h_max = {2 * radius:.6g}) for the minimum image to be unique; use a larger "
                        f"box or a smaller h"
                    )
                lengths[a] = L
                dims[a] = max(1, int(math.floor(L / radius)))
                cell[a] = L / dims[a]
            else:
                cell[a] = radius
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
        self.grid = wp.HashGrid(*self.dims, device=device, dtype=T)
        self._scaled = wp.empty(n, dtype=vec, device=device)
        ctx = factory.neighbour_context(dtype)()
        ctx.grid = self.grid.id
        ctx.inv_cell = vec(*(1.0 / cell))
        ctx.query_radius = T(max(radius / cell[a] for a in range(dim)))
        ctx.box_len = vec(*lengths)
        ctx.support = T(support)
        self.context = ctx
        self.n = n

    def build(self, positions_wp) -> None:
        """(Re)build the cell lists for the current positions (no host synchronisation)."""
        wp.launch(factory.scale_points_kernel(self.dtype), dim=self.n,
                  inputs=[positions_wp, self.context.inv_cell, self._scaled], device=self.device)
        self.grid.build(self._scaled, 1.0)

    def pair_counts(self, positions_wp, h_wp):
        """Per particle, the number of interacting neighbours (a Warp int32 array)."""
        count = wp.zeros(self.n, dtype=wp.int32, device=self.device)
        factory.launch_gather(factory.pair_list_kernel(self.dim, self.periodic, self.dtype, False), self.n, [self.context, positions_wp, h_wp, count, count], self.device)
        return count

    def pairs(self, positions_wp, h_wp) -> tuple[np.ndarray, np.ndarray]:
        """Every ordered pair (i, j), i != j, with r_ij < R max(h_i, h_j), sorted by (i, j)."""
        count = self.pair_counts(positions_wp, h_wp)
        c = count.numpy().astype(np.int64)
        offset = np.concatenate([[0], np.cumsum(c)[:-1]]).astype(np.int32)
        total = int(c.sum())
        out = wp.zeros(max(total, 1), dtype=wp.int32, device=self.device)
        factory.launch_gather(factory.pair_list_kernel(self.dim, self.periodic, self.dtype, True), self.n, [self.context, positions_wp, h_wp, wp.array(offset, device=self.device), out], self.device)
        j = out.numpy()[:total].astype(np.int64)
        i = np.repeat(np.arange(self.n), c)
        order = np.lexsort((j, i))
        return i[order], j[order]

