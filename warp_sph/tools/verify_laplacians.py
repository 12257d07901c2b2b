"""Verification of the declared Laplacian properties, and the lattice moments per kernel and h/dx
(docs/theory.md §2.8): `warp-sph verify --laplacians`, `--moments`."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..base.config import resolve_device, resolve_dtype
from ..base.errors import unknown_name
from ..kernels import get_kernel, kernel_names
from ..ops.evaluate import Evaluator
from ..ops.laplacian import laplacian
from ..ops.spec import laplacian_info, laplacian_names
from ..particles import SETS, lattice, make_set, smooth_field
from .verify import TOLERANCES, base_resolution, interior_mask, observed_order, weighted_l2


@dataclass
class LaplacianRow:
    """What verify measures of one Laplacian on one set:

    moment           max_i |n_i - 1| (interior), n_i = sum_j w_j lambda_ij r_ij^2 / (2 d) of the unnormalised weight
    quadratic_error  max_a max_i |L(x_a^2)_i - 2| / 2 over particles whose support (and their neighbours') does not
                     wrap a periodic face
    symmetry         |<L f, g>_h - <f, L g>_h| / sum_i w_i |L(f)_i g_i|, random f, g
    conservation     |sum_i w_i L(f)_i| / sum_i w_i |L(f)_i|, random f
    dissipation      <L f, f>_h / sum_i w_i |L(f)_i f_i| (<= 0: negative semi-definite)
    order            of the weighted L2 error of L on the smooth field prod_a sin(k_a x_a + phase_a)"""

    laplacian: str
    set: str
    dim: int
    n: int
    moment: float
    quadratic_error: float
    symmetry: float
    conservation: float
    dissipation: float
    order: float
    errors: list = field(default_factory=list)
    checks: dict = field(default_factory=dict)


def verify_laplacian(name: str, sets=SETS, dims=(1, 2, 3), kernel: str = "wendland_c2", dtype: str = "float64",
                     device=None, levels: int = 3, seed: int = 1) -> list[LaplacianRow]:
    """The declared properties of one Laplacian plugin (symmetric, exact for quadratics on lattices) on the
    verification sets, and its observed order on a smooth field (see :class:`LaplacianRow`)."""
    spec = laplacian_info(name)
    tol = TOLERANCES[dtype if dtype in TOLERANCES else "float64"]
    rng = np.random.default_rng(seed)
    R = get_kernel(kernel).support
    rows = []
    for dim in dims:
        n0 = base_resolution(dim, kernel)
        for kind in sets:
            p = make_set(kind, n0, dim, seed=seed)
            x = p.positions
            f, g = rng.standard_normal(p.n), rng.standard_normal(p.n)
            Lf, moment = laplacian(p, f, name, kernel, dtype, device, return_moment=True)
            Lg = laplacian(p, g, name, kernel, dtype, device)
            w = p.volumes
            scale = float(np.sum(w * np.abs(Lf * g)))
            sym = float(abs(np.sum(w * Lf * g) - np.sum(w * f * Lg)) / scale)
            cons = float(abs(np.sum(w * Lf)) / np.sum(w * np.abs(Lf)))
            diss = float(np.sum(w * Lf * f) / np.sum(w * np.abs(Lf * f)))
            mask = interior_mask(p, 2.02 * R * float(p.h.max()))
            if kind == "truncated":  # bounded: its supports are cut at the block's faces
                lo, hi = x.min(axis=0), x.max(axis=0)
                mask &= np.all((x - lo > 2.02 * R * p.h.max()) & (hi - x > 2.02 * R * p.h.max()), axis=1)
            quad = max((float(np.max(np.abs(laplacian(p, x[:, a] ** 2, name, kernel, dtype, device)[mask] - 2.0)))
                        / 2.0 if mask.any() else float("nan")) for a in range(dim))
            mom = float(np.max(np.abs(moment[mask] - 1.0))) if mask.any() else float("nan")
            errs, dxs = [], []
            for lev in range(levels if dim < 3 else 2):
                nl = n0 * 2**lev
                pl = p if lev == 0 else make_set(kind, nl, dim, seed=seed + lev)
                fs, _ = smooth_field(pl)
                L = pl.box[:, 1] - pl.box[:, 0]
                exact = -float(np.sum((2 * np.pi / L) ** 2)) * fs
                got = laplacian(pl, fs, name, kernel, dtype, device)
                keep = np.ones(pl.n, bool)
                if kind == "truncated":
                    lo, hi = pl.positions.min(axis=0), pl.positions.max(axis=0)
                    keep = np.all((pl.positions - lo > 2.02 * R * pl.h.max())
                                  & (hi - pl.positions > 2.02 * R * pl.h.max()), axis=1)
                errs.append(weighted_l2((got - exact)[keep, None], exact[keep, None], pl.volumes[keep]))
                dxs.append(1.0 / nl)
            row = LaplacianRow(name, kind, dim, p.n, mom, quad, sym, cons, diss, observed_order(dxs, errs), errs)
            row.checks = {
                "symmetric": ("ok" if sym <= tol["duality"] and cons <= tol["conservation"] else "FAIL")
                if spec.symmetric else "n/a",
                "dissipative": ("ok" if diss <= tol["duality"] else "FAIL") if spec.symmetric else
                ("holds" if diss <= 0 else "violated"),
                "exact_quadratic": (("ok" if quad <= tol["exact"] else "FAIL") if spec.exact_quadratic_lattice
                                    and kind == "lattice" else ("holds" if quad <= tol["exact"] else "violated")),
            }
            rows.append(row)
    return rows


def verify_laplacians(laplacians=None, sets=SETS, dims=(1, 2, 3), kernel: str = "wendland_c2",
                      dtype: str = "float64", device=None, levels: int = 3, seed: int = 1) -> list[LaplacianRow]:
    """:func:`verify_laplacian` for the named Laplacians (all registered ones by default)."""

    names = laplacian_names() if laplacians is None else ([laplacians] if isinstance(laplacians, str)
                                                           else list(laplacians))
    for n in names:
        laplacian_info(n)
    for s in sets:
        if s not in SETS:
            raise unknown_name("verification set", s, SETS)
    dtype, device = resolve_dtype(dtype), resolve_device(device)
    return [r for n in names for r in verify_laplacian(n, sets, dims, kernel, dtype, device, levels, seed)]


def laplacian_table(rows) -> str:
    head = (f"{'laplacian':18s} {'set':9s} {'d':>1s} {'N':>6s} {'|n-1|':>9s} {'quad.err':>9s} {'symmetry':>9s} "
            f"{'conserv.':>9s} {'<Lf,f>':>9s} {'order':>6s}  declared properties")
    lines = [head, "-" * len(head)]
    for r in rows:
        checks = " ".join(f"{k}:{v}" for k, v in r.checks.items())
        lines.append(f"{r.laplacian:18s} {r.set:9s} {r.dim:1d} {r.n:6d} {r.moment:9.2e} {r.quadratic_error:9.2e} "
                     f"{r.symmetry:9.2e} {r.conservation:9.2e} {r.dissipation:9.2e} {r.order:6.2f}  {checks}")
    fails = [f"{r.laplacian} [{r.set} {r.dim}-D]: declared {k} does not hold"
             for r in rows for k, v in r.checks.items() if v == "FAIL"]
    lines.append("all declared properties hold" if not fails else "FAILED:\n  " + "\n  ".join(fails))
    return "\n".join(lines)


def lattice_moments(kernels=None, h_factors=(1.2, 1.3, 1.5, 2.0), dims=(1, 2, 3), dtype: str = "float64",
                    device=None) -> list[dict]:
    """The quadrature moments of the lattice at a fixed h/dx, per kernel: the first moment
    m1 = sum_j V_j (x_j - x_i)_a dW_ij/dx_a (1 in the continuum: the factor on every uncorrected gradient, so the
    wave speed and the hydrostatic pressure gradient of schemes that use one) and the Morris Laplacian's second
    moment n (its factor on every Laplacian). Neither falls under refinement at fixed h/dx."""

    out = []
    for kname in kernel_names() if kernels is None else kernels:
        R = get_kernel(kname).support
        for dim in dims:
            for hf in h_factors:
                n = int(math.ceil(2.6 * R * hf)) * 2 + {1: 8, 2: 4, 3: 2}[dim]
                p = lattice(n, dim, h_factor=hf)
                ev = Evaluator(p, kname, dtype, device)
                mask = interior_mask(p, 1.01 * ev.radius)
                m1 = ev.gradient(p.positions[:, 0].copy(), "classic")[:, 0]
                _, nm = laplacian(p, np.zeros(p.n), "morris", kname, dtype, device, return_moment=True)
                out.append({"kernel": kname, "dim": dim, "h_dx": hf, "first_moment": float(np.mean(m1[mask])),
                            "laplacian_moment": float(np.mean(nm[mask]))})
    return out
