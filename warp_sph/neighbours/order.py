# NOTE: no `from __future__ import annotations` here: Warp must evaluate kernel annotations.
"""The cell order: particle arrays kept physically sorted by grid cell (fluid first, then walls).

Sorting only changes the summation order and the speed, never which pairs interact; results come back in the
set-up's order (:meth:`CellOrder.to_user`)."""

import functools

import numpy as np
import warp as wp

from ..base.types import warp_types
from .grid import cell_funcs, neighbour_context
from .nlist import NeighbourGrid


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
        self.grid.invalidate(x)  # a neighbour list (and a chunked HashGrid) names slots: refill it
        self.sorts += 1

    def order_numpy(self) -> np.ndarray:
        """The current permutation as int64 numpy: slot s holds the caller's particle ``order_numpy()[s]``."""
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
