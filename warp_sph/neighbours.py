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



class CellOrder:
    """Keeps a particle set physically sorted by grid cell: slot k holds particle ``order[k]``.

    ``apply()`` sorts the slots by (group, cell) — group 0 the particles below ``split`` (the fluid), 1 the rest
    (walls, which then stay behind the fluid) — with Warp's stable radix sort and permutes every registered
    array in place (through one scratch array per element kind), so that graphs and closures holding the arrays
    stay valid. All device work, no host synchronisation; the scratch is allocated once. Kernels launched over
    a sorted set take thread t as slot t (``ordered=True`` in the factory): consecutive threads then read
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
        T, vec, mat = factory._types(grid.dtype)
        elem = {"scalar": T, "vec": vec, "mat": mat, "int": wp.int32}
        self._scratch = {kind: wp.empty(self.n, dtype=elem[kind], device=self.device)
                         for kind in {k for _, k in self.arrays.values()}}
        ncell = int(np.prod(grid.dims))
        self._end_bit = 31 if self.split < self.n else max(1, int(ncell - 1).bit_length())
        self.sorts = 0

    def apply(self, x) -> None:
        """Sort by the cells of the positions x (a registered array or one in the same slot order)."""
        ctx = self.grid.context
        dims = wp.vec3i(*self.grid.dims)
        wp.launch(factory.cell_key_kernel(self.grid.dtype), dim=self.n,
                  inputs=[x, ctx.inv_cell, dims, self.split, self._keys, self._perm], device=self.device)
        wp.utils.radix_sort_pairs(self._keys, self._perm, self.n, end_bit=self._end_bit)
        perm = self._perm[: self.n]
        for a, kind in self.arrays.values():
            s = self._scratch[kind]
            wp.launch(factory.permute_kernel(self.grid.dtype, kind), dim=self.n, inputs=[a, perm, s],
                      device=self.device)
            wp.copy(a, s)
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
