"""The Warp types of one floating-point dtype: the scalar, the 3-vector and the 3x3 matrix every kernel uses.

2-D and 1-D sets are stored in 3-vectors with the unused components zero, so one code path serves all
dimensions (unused axes of a correction matrix are set to the identity).
"""

from __future__ import annotations

import functools

import warp as wp

from .config import resolve_dtype, warp_dtype


@functools.cache
def _types(name: str):
    T = warp_dtype(name)
    return T, wp.types.vector(3, T), wp.types.matrix((3, 3), T)


def warp_types(dtype) -> tuple:
    """(T, vec3, mat33) of a dtype ('float32', 'float64', or a numpy / Warp float type)."""
    return _types(resolve_dtype(dtype))
