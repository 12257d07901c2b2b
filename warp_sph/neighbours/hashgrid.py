# NOTE: no `from __future__ import annotations` here: Warp must evaluate kernel annotations.
"""Search "hashgrid": Warp's ``wp.HashGrid`` over the positions in grid coordinates (see :mod:`.grid`)."""

import functools

import warp as wp

from ..base.types import warp_types


@functools.cache
def scale_kernel(dtype: str):
    """out[i] = x[i] in grid coordinates (cw_mul(x, inv_cell): unit cells), what the HashGrid is built over."""
    T, vec, _ = warp_types(dtype)

    @wp.kernel(enable_backward=False, module="unique")
    def scale(x: wp.array(dtype=vec), inv_cell: vec, out: wp.array(dtype=vec)):
        i = wp.tid()
        out[i] = wp.cw_mul(x[i], inv_cell)

    return scale


class HashGridCells:
    """Search "hashgrid": a ``wp.HashGrid`` of dims cells over n points in grid coordinates (cell width 1), its
    buffers reserved at set-up (a build inside a captured graph must not allocate); ``build`` takes the same
    arguments as :meth:`CellGrid.build` and ignores the flag (Warp's build cannot be gated on the device)."""

    def __init__(self, n: int, dims, dtype: str, device: str):
        T, vec, _ = warp_types(dtype)
        self.n, self.dtype, self.device = n, dtype, device
        self.hash = wp.HashGrid(int(dims[0]), int(dims[1]), int(dims[2]), device=device, dtype=T)
        self.hash.reserve(max(1, n))
        self.scaled = wp.zeros(max(1, n), dtype=vec, device=device)  # (a grid never built: queries find nothing)

    @property
    def id(self):
        return self.hash.id

    def build(self, flag, ctx, x) -> None:
        if self.n == 0:
            return
        wp.launch(scale_kernel(self.dtype), dim=self.n, inputs=[x, ctx.inv_cell, self.scaled], device=self.device)
        self.hash.build(self.scaled, 1.0)
