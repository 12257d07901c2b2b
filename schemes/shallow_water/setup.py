"""What a case hands the shallow-water scheme: particles, bathymetry, initial state, boundaries, references; and
the particle-line generator cases build them with."""

import numpy as np

from warp_sph.plugin import InputError

from .passes import BOUNDARIES


class ShallowWaterSetup:
    """What a case hands the scheme: particles, bathymetry, initial state, boundaries, references."""

    def __init__(self, x, w, ell, Z, h, q, domain, left="wall", right="wall", left_value=0.0, right_value=0.0,
                 periodic=False, bathymetry=None, H0=None):
        if bathymetry is not None:
            bathymetry = as_bathymetry(bathymetry)
        if Z is None:
            if bathymetry is None:
                raise InputError("give the bed either at the particles (Z) or as bathymetry (function or samples)")
            Z = bathymetry(np.asarray(x, dtype=np.float64))
        self.x, self.w, self.ell, self.Z, self.h, self.q = (np.asarray(a, dtype=np.float64) for a in
                                                            (x, w, ell, Z, h, q))
        self.domain = tuple(float(v) for v in domain)
        self.left, self.right = left, right
        self.left_value, self.right_value = float(left_value), float(right_value)
        self.periodic = bool(periodic)
        self.bathymetry = bathymetry  # callable Z(x) (numpy), used by moving particles
        self.H0 = H0
        for side in (left, right):
            if side not in BOUNDARIES:
                raise InputError(f"unknown boundary {side!r}; use one of {sorted(BOUNDARIES)} (or periodic=True)")
        if np.any(self.h < 0):
            raise InputError("initial depth must be >= 0 everywhere")
        if np.any(self.Z < 0):
            raise InputError("bathymetry must be >= 0 (shift the datum so that Z >= 0, docs/theory.md §4.3)")


def as_bathymetry(spec):
    """A bed Z(x) from a function of x (numpy in, numpy out) or from samples (x_k, Z_k), linearly interpolated."""
    if callable(spec):
        return spec
    try:
        xs, zs = (np.asarray(a, dtype=np.float64) for a in spec)
    except (TypeError, ValueError):
        raise InputError("bathymetry must be a function Z(x) or samples (x_k, Z_k)") from None
    if xs.ndim != 1 or xs.shape != zs.shape or xs.size < 2 or np.any(np.diff(xs) <= 0):
        raise InputError("bathymetry samples need matching 1-D arrays x_k (strictly increasing, >= 2) and Z_k")
    if not np.all(np.isfinite(zs)):
        raise InputError("bathymetry samples contain non-finite values")
    return lambda x: np.interp(np.asarray(x, dtype=np.float64), xs, zs)


def particle_line(lo: float, hi: float, dx: float, jitter: float = 0.0, h_factor: float = 1.3,
                  h_variation: float = 0.0, seed: int = 0):
    """Cell-centred 1-D particles on [lo, hi] with jitter (fraction of dx), Voronoi weights and per-particle
    smoothing lengths h_factor * dx * (1 + h_variation U(-1, 1))."""
    if not dx > 0 or not hi > lo:
        raise InputError("need dx > 0 and hi > lo")
    n = int(round((hi - lo) / dx))
    if n < 4:
        raise InputError(f"dx = {dx} leaves {n} particles on [{lo}, {hi}]; use a smaller dx")
    if not 0 <= jitter < 0.5:
        raise InputError(f"jitter must be in [0, 0.5) of dx; got {jitter}")
    if not 0 <= h_variation < 0.9:
        raise InputError(f"h_variation must be in [0, 0.9); got {h_variation}")
    d = (hi - lo) / n
    rng = np.random.default_rng(seed)
    x = lo + (np.arange(n) + 0.5) * d + rng.uniform(-jitter, jitter, n) * d
    x = np.sort(x)
    edges = np.concatenate([[lo], 0.5 * (x[1:] + x[:-1]), [hi]])
    w = np.diff(edges)
    ell = h_factor * d * (1.0 + h_variation * rng.uniform(-1.0, 1.0, n))
    return x, w, ell


#: dimensions of the fields and diagnostics (warp_sph/io/units.py): a 1-D run is per unit width, its "mass" is
#: the water volume sum_i w_i h_i (L2 per unit width) and its momentum sum_i w_i q_i
DIMENSIONS = {"x": "L", "depth": "L", "surface": "L", "bed": "L", "velocity": "L T-1", "discharge": "L2 T-1",
              "weight": "L", "smoothing_length": "L", "t": "T", "dt": "T", "step": "1", "mass": "L2",
              "momentum": "L3 T-1", "max_velocity": "L T-1", "max_surface_deviation": "L", "min_depth": "L",
              "energy": "L4 T-2", "front_excess": "1"}
