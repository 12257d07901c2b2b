"""Particle sets: positions, quadrature weights (volumes), smoothing lengths, optional grad h.

numpy in, numpy out; everything is validated here so that bad input fails before any kernel
compiles. Generators build the study sets: regular, jittered and graded lattices and a truncated
block with free-surface edges, in 1, 2 and 3 dimensions.
"""

from __future__ import annotations

import numpy as np

from .base.errors import InputError


def _as_float_array(name: str, value, shape_hint: str) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be numeric, shaped {shape_hint}") from None
    if not np.all(np.isfinite(a)):
        bad = int(np.argwhere(~np.isfinite(a.reshape(a.shape[0], -1) if a.ndim else a.reshape(1)))[0][0])
        raise InputError(f"{name} contains non-finite values (first at index {bad}); give finite numbers")
    return a


class Particles:
    """A particle set in d = 1, 2 or 3 dimensions.

    Parameters
    ----------
    positions : array_like
        (N, d) positions (a 1-D array of length N is taken as N points in 1-D).
    volumes : array_like or float
        (N,) or scalar, the quadrature weights w_i (> 0).
    h : array_like or float
        (N,) or scalar smoothing lengths (> 0).
    grad_h : array_like, optional
        (N, d) or None. Operators that need it compute it with the `renormalised` operator applied to h when it
        is not given.
    box : array_like, optional
        Per-axis (lo, hi), shape (d, 2); required where an axis is periodic.
    periodic : bool or sequence of bool, optional
        Per-axis booleans (or one boolean for all axes).

    Raises
    ------
    InputError
        Shapes that do not match, non-finite or non-positive volumes or smoothing lengths, a periodic axis without
        a box.
    """

    def __init__(self, positions, volumes, h, grad_h=None, box=None, periodic=None):
        x = _as_float_array("positions", positions, "(N, d)")
        if x.ndim == 1:
            x = x[:, None]
        if x.ndim != 2 or x.shape[1] not in (1, 2, 3):
            raise InputError(f"positions must be shaped (N, d) with d in 1, 2, 3; got shape {np.shape(positions)}")
        n, d = x.shape
        if n < 1:
            raise InputError("positions is empty; give at least one particle")
        self.positions = x
        self.volumes = self._per_particle("volumes", volumes, n)
        self.h = self._per_particle("h", h, n)
        if grad_h is not None:
            g = _as_float_array("grad_h", grad_h, f"({n}, {d})")
            if d == 1 and g.ndim == 1:
                g = g[:, None]
            if g.shape != (n, d):
                raise InputError(f"grad_h must be shaped ({n}, {d}), like positions; got {g.shape}")
            grad_h = g
        self.grad_h = grad_h

        if periodic is None:
            periodic = (False,) * d
        elif isinstance(periodic, (bool, np.bool_)):
            periodic = (bool(periodic),) * d
        periodic = tuple(bool(p) for p in periodic)
        if len(periodic) != d:
            raise InputError(f"periodic must give one boolean per axis ({d}); got {len(periodic)}")
        self.periodic = periodic

        if box is not None:
            b = _as_float_array("box", box, f"({d}, 2)")
            if b.shape == (2,) and d == 1:
                b = b[None, :]
            if b.shape != (d, 2):
                raise InputError(f"box must be per-axis (lo, hi) pairs, shaped ({d}, 2); got {b.shape}")
            if np.any(b[:, 1] <= b[:, 0]):
                raise InputError("box: every axis needs hi > lo")
            box = b
        elif any(periodic):
            raise InputError("a periodic axis needs a box: pass box=[(lo, hi), ...] with one pair per axis")
        self.box = box
        for a in range(d):
            if periodic[a]:
                lo, hi = box[a]
                out = np.nonzero((x[:, a] < lo) | (x[:, a] >= hi))[0]
                if out.size:
                    k = int(out[0])
                    raise InputError(
                        f"{out.size} particle(s) outside the periodic box on axis {a} (first: particle {k} at "
                        f"{x[k, a]:.6g}, box [{lo:.6g}, {hi:.6g})); wrap them first, e.g. "
                        f"lo + np.mod(x - lo, hi - lo)"
                    )

    @staticmethod
    def _per_particle(name: str, value, n: int) -> np.ndarray:
        a = _as_float_array(name, value, f"({n},) or a scalar")
        if a.ndim == 0:
            a = np.full(n, float(a))
        if a.shape != (n,):
            raise InputError(f"{name} must be a scalar or shaped ({n},); got {a.shape}")
        bad = np.nonzero(~(a > 0))[0]
        if bad.size:
            raise InputError(f"{name} must be > 0 everywhere; particle {int(bad[0])} has {name} = {a[bad[0]]:.6g}")
        return a

    @property
    def n(self) -> int:
        """The number of particles N."""
        return self.positions.shape[0]

    @property
    def dim(self) -> int:
        """The dimension d of the set (1, 2 or 3)."""
        return self.positions.shape[1]

    def __len__(self) -> int:
        return self.n

    def box_lengths(self) -> np.ndarray:
        """Per-axis box length (0 where no box is given)."""
        if self.box is None:
            return np.zeros(self.dim)
        return self.box[:, 1] - self.box[:, 0]

    def replace(self, **kw) -> "Particles":
        """A copy with some attributes replaced (positions, volumes, h, grad_h, box, periodic)."""
        args = dict(positions=self.positions, volumes=self.volumes, h=self.h, grad_h=self.grad_h,
                    box=self.box, periodic=self.periodic)
        args.update(kw)
        return Particles(**args)

    def __repr__(self) -> str:
        return (f"Particles(n={self.n}, dim={self.dim}, h=[{self.h.min():.3g}, {self.h.max():.3g}], "
                f"periodic={self.periodic}, grad_h={'given' if self.grad_h is not None else 'None'})")


# ------------------------------------------------------------------------------------------ generators


def _axis_counts(n, dim: int) -> tuple:
    if dim not in (1, 2, 3):
        raise InputError(f"dimension must be 1, 2 or 3, got {dim!r}")
    counts = (n,) * dim if np.isscalar(n) else tuple(n)
    if len(counts) != dim or any(int(c) < 1 for c in counts):
        raise InputError(f"n must be a positive count per axis ({dim} of them)")
    return tuple(int(c) for c in counts)


def _box(dim, lo, hi):
    lo = np.broadcast_to(np.asarray(lo, dtype=np.float64), (dim,))
    hi = np.broadcast_to(np.asarray(hi, dtype=np.float64), (dim,))
    if np.any(hi <= lo):
        raise InputError("lattice: need hi > lo on every axis")
    return np.stack([lo, hi], axis=1)


def _grid(counts, box):
    axes = [box[a, 0] + (np.arange(c) + 0.5) * (box[a, 1] - box[a, 0]) / c for a, c in enumerate(counts)]
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=1)


def lattice(n, dim: int, h_factor: float = 1.3, lo=0.0, hi=1.0, periodic=True) -> Particles:
    """Regular cell-centred lattice with n points per axis in [lo, hi)^d; h = h_factor * dx."""
    counts = _axis_counts(n, dim)
    box = _box(dim, lo, hi)
    dxs = (box[:, 1] - box[:, 0]) / np.asarray(counts)
    x = _grid(counts, box)
    vol = float(np.prod(dxs))
    h = h_factor * vol ** (1.0 / dim)
    return Particles(x, vol, h, box=box, periodic=periodic)


def jittered_lattice(n, dim: int, jitter: float = 0.2, seed: int = 0, h_factor: float = 1.3, lo=0.0, hi=1.0,
                     periodic=True) -> Particles:
    """Lattice with every coordinate moved by U(-jitter, +jitter) * dx (seeded); volumes stay dx^d."""
    if not 0.0 <= jitter < 0.5:
        raise InputError(f"jitter is a fraction of dx in [0, 0.5); got {jitter}")
    base = lattice(n, dim, h_factor, lo, hi, periodic)
    dxs = base.box_lengths() / np.asarray(_axis_counts(n, dim))
    rng = np.random.default_rng(seed)
    x = base.positions + rng.uniform(-jitter, jitter, base.positions.shape) * dxs
    per = base.periodic
    for a in range(dim):
        lo_a, hi_a = base.box[a]
        if per[a]:
            x[:, a] = lo_a + np.mod(x[:, a] - lo_a, hi_a - lo_a)
    return base.replace(positions=x)


def _grading(ratio: float):
    """Periodic map xi -> phi(xi) on [0,1) with phi' = 1 + a cos(2 pi xi), max/min spacing = ratio."""
    a = (ratio - 1.0) / (ratio + 1.0)

    def phi(s):
        return s + a * np.sin(2 * np.pi * s) / (2 * np.pi)

    def dphi(s):
        return 1.0 + a * np.cos(2 * np.pi * s)

    def d2phi(s):
        return -2 * np.pi * a * np.sin(2 * np.pi * s)

    return phi, dphi, d2phi


def graded_lattice(n, dim: int, ratio: float = 2.0, h_factor: float = 1.3, lo=0.0, hi=1.0, periodic=True,
                   jitter: float = 0.0, seed: int = 0, exact_grad_h: bool = False) -> Particles:
    """Lattice with smoothly varying spacing and h on every axis (variable resolution).

    The map x = lo + L phi(xi), phi' = 1 + a cos(2 pi xi), gives a spacing ratio max/min = `ratio` and is
    periodic, so the set tiles a periodic box. Volumes are the local cell volumes, h_i = h_factor *
    w_i^(1/d). With exact_grad_h the analytic grad h is attached (otherwise operators estimate it)."""
    if ratio < 1.0:
        raise InputError(f"graded_lattice: ratio is max/min spacing, >= 1; got {ratio}")
    counts = _axis_counts(n, dim)
    box = _box(dim, lo, hi)
    L = box[:, 1] - box[:, 0]
    phi, dphi, d2phi = _grading(ratio)
    xi = _grid(counts, np.array([[0.0, 1.0]] * dim))
    if jitter:
        rng = np.random.default_rng(seed)
        xi = np.mod(xi + rng.uniform(-jitter, jitter, xi.shape) / np.asarray(counts), 1.0)
    x = box[:, 0] + L * phi(xi)
    spacing = L / np.asarray(counts) * dphi(xi)  # local spacing per axis
    vol = np.prod(spacing, axis=1)
    h = h_factor * vol ** (1.0 / dim)
    grad_h = None
    if exact_grad_h:
        # h = c prod_a phi'(xi_a)^(1/d), dh/dx_a = (dh/dxi_a) / (L_a phi'(xi_a))
        grad_h = h[:, None] / dim * d2phi(xi) / dphi(xi) / (L * dphi(xi))
    for a in range(dim):
        if periodic if isinstance(periodic, bool) else periodic[a]:
            x[:, a] = box[a, 0] + np.mod(x[:, a] - box[a, 0], L[a])
    return Particles(x, vol, h, grad_h=grad_h, box=box, periodic=periodic)


def truncated_block(n, dim: int, h_factor: float = 1.3, jitter: float = 0.0, seed: int = 0, lo=0.0,
                    hi=1.0) -> Particles:
    """A block of fluid with free-surface edges on every face: kernel support truncated at the boundary."""
    if jitter:
        return jittered_lattice(n, dim, jitter, seed, h_factor, lo, hi, periodic=False)
    return lattice(n, dim, h_factor, lo, hi, periodic=False)


# ------------------------------------------------------------------------------------ verification sets

#: the particle-set kinds every operator is verified and studied on
SETS = ("lattice", "jittered", "graded", "truncated")


def make_set(kind: str, n: int, dim: int, h_factor: float = 1.3, seed: int = 0):
    """The study sets used by verify (public so studies and tests use the same ones)."""
    if kind == "lattice":
        return lattice(n, dim, h_factor)
    if kind == "jittered":
        return jittered_lattice(n, dim, jitter=0.2, seed=seed, h_factor=h_factor)
    if kind == "graded":
        return graded_lattice(n, dim, ratio=2.0, h_factor=h_factor)
    if kind == "truncated":
        return truncated_block(n, dim, h_factor)
    raise InputError(f"unknown particle set {kind!r}; use one of {SETS}")


def smooth_field(p):
    """A smooth field with its exact gradient at the particles of p: prod_a sin(2 pi x_a / L_a + phase_a)."""
    return smooth_field_at(p.positions, p.box)


def smooth_field_at(x: np.ndarray, box: np.ndarray):
    """The smooth field prod_a sin(2 pi (x_a - lo_a) / L_a + phase_a) of the box and its gradient at points x."""
    dim = x.shape[1]
    L = box[:, 1] - box[:, 0]
    ph = np.array([0.3, 0.7, 1.1])[:dim]
    k = 2 * np.pi / L
    s = np.sin(k * (x - box[:, 0]) + ph)
    c = np.cos(k * (x - box[:, 0]) + ph)
    f = np.prod(s, axis=1)
    grad = np.stack([k[a] * c[:, a] * np.prod(np.delete(s, a, axis=1), axis=1) for a in range(dim)], axis=1)
    return f, grad
