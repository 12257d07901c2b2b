"""Verification of the declared operator properties (docs/theory.md §2).

For every operator, on lattice, jittered, graded (variable h) and truncated (free-surface) sets in
1, 2 and 3 dimensions:

- zero-order residual   max_i |D(1)_i| h_i            (dimensionless; 0 iff exact for constants)
- linear error          max_i |D(a.x + b)_i - a| / |a|  (particles whose support does not wrap a
                                                        periodic face; all particles on bounded sets)
- duality defect        sum_a |<D_a f, g>_h + <f, D*_a g>_h| / sum_i w_i sum_a |D_a(f)_i g_i|
                        against the declared adjoint D*, random f and g
- conservation defect   |sum_i w_i D(f)_i| / sum_i w_i |D(f)_i|, random f
- flux antisymmetry     max_ij |A_ij + A_ji| / max_ij |A_ij| of the declared flux pair gradient (conservative
                        operators that flux-form schemes use: it must vanish for their pair fluxes to cancel)
- weak error            max_phi |<D f, phi>_h - int phi grad f| / |int phi grad f| over smooth compactly supported
                        test functions phi (the dual-norm error a conservative scheme needs to converge, Lanson &
                        Vila 2008), its observed order, and weak_h: the discrete integration by parts
                        |<D f, phi>_h + <f, grad phi>_h| / |<f, grad phi>_h| (the operator's part of the weak error)

Properties an operator declares for closed sets only (``closed_sets_only``) are judged as declared on the sets
whose supports are complete (lattice, jittered, graded: periodic) and reported as measured on the truncated set.
- observed order        of the weighted L2 error on a smooth field, fitted over refinements at fixed h/dx

A declared property must hold to round-off (exactness <= 1e-10, duality and conservation <= 1e-12 in
float64); what is not declared is reported as it comes out ("expected failures" such as `classic` not
being conservative show up as violated, as they should).
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import asdict, dataclass, field

import numpy as np

from ..base.config import resolve_device, resolve_dtype
from ..base.errors import unknown_name
from ..base.smoke import smoke_steps
from ..kernels import get_kernel
from ..ops.evaluate import Evaluator
from ..ops.spec import operator_info, operator_names
from ..particles import SETS, make_set, smooth_field, smooth_field_at

TOLERANCES = {
    "float64": {"exact": 1e-10, "duality": 1e-12, "conservation": 1e-12},
    "float32": {"exact": 5e-4, "duality": 1e-5, "conservation": 1e-5},
}


def base_resolution(dim: int, kernel: str) -> int:
    """Points per axis of the coarsest verification set: a periodic box must hold more than twice the
    largest support (graded sets have h_max ~ 1.33 h)."""
    R = get_kernel(kernel).support
    base = {1: 32, 2: 16, 3: 10}[dim]
    return int(math.ceil(base * R / 2.0))


@dataclass
class VerifyRow:
    operator: str
    set: str
    dim: int
    n: int
    zero_order: float
    linear_error: float
    duality: float | None
    conservation: float
    order: float
    flux_antisymmetry: float | None = None
    weak: float = float("nan")
    weak_h: float = float("nan")
    weak_order: float = float("nan")
    errors: list = field(default_factory=list)  # smooth-field errors per refinement level
    weak_errors: list = field(default_factory=list)  # weak errors per refinement level
    fallbacks: int = 0
    checks: dict = field(default_factory=dict)  # property -> "ok" | "FAIL" | "violated" | "holds"


#: what the columns and the words of the table mean
LEGEND = """\
columns: |D(1)|h the zero-order residual; lin.err the error on a linear field (interior particles); duality the
defect against the declared adjoint; conserv. the conservation defect; flux the antisymmetry defect of the flux
pair; order / w.order the observed pointwise / weak orders on a smooth field (n/a: one level only; 3-D with --full)
words: ok = a declared property that holds; FAIL = a declared property that does not hold (exit 1); holds = not
declared, holds on this set; violated = not declared, does not hold here (expected: e.g. classic is not
conservative); a property declared for closed sets only is judged on the periodic sets and measured elsewhere"""


@dataclass
class VerifyReport:
    """What :func:`~warp_sph.verify` returns: one row per operator, set kind and dimension.

    Attributes:
        rows: the measured defects of each (operator, set, dimension) and the verdict per property (``checks``:
            property -> "ok", "FAIL", "holds" or "violated", see ``LEGEND``).
        kernel: the smoothing kernel, dtype and device the checks ran with (``dtype``, ``device``).
        tolerances: the tolerance each check was judged against.
    """

    rows: list
    kernel: str
    dtype: str
    device: str
    tolerances: dict

    @property
    def failures(self) -> list[str]:
        """One line per declared property that does not hold (empty when everything declared holds)."""
        return [f"{r.operator} [{r.set} {r.dim}-D]: declared {p} does not hold"
                for r in self.rows for p, v in r.checks.items() if v == "FAIL"]

    @property
    def ok(self) -> bool:
        """Whether every declared property holds (``warp-sph verify`` exits 1 otherwise)."""
        return not self.failures

    def to_dict(self) -> dict:
        """The report as plain data (what ``warp-sph verify --json`` prints)."""
        return {"kernel": self.kernel, "dtype": self.dtype, "device": self.device, "tolerances": self.tolerances,
                "ok": self.ok, "failures": self.failures, "rows": [asdict(r) for r in self.rows]}

    def to_json(self) -> str:
        """:meth:`to_dict` as indented JSON."""
        return json.dumps(self.to_dict(), indent=1)

    def table(self) -> str:
        """The report as the text table ``warp-sph verify`` prints, with its legend."""

        def fmt(v):
            return "   n/a   " if v is None else f"{v:9.2e}"

        def order(v, width):
            return f"{'n/a':>{width}s}" if not math.isfinite(v) else f"{v:{width}.2f}"

        head = (f"{'operator':26s} {'set':9s} {'d':>1s} {'N':>6s} {'|D(1)|h':>9s} {'lin.err':>9s} "
                f"{'duality':>9s} {'conserv.':>9s} {'flux':>9s} {'order':>6s} {'weak':>9s} {'w.order':>7s}  "
                f"declared properties")
        lines = [f"kernel {self.kernel}, {self.dtype}, device {self.device}", head, "-" * len(head)]
        for r in self.rows:
            checks = " ".join(f"{k}:{v}" for k, v in r.checks.items())
            lines.append(f"{r.operator:26s} {r.set:9s} {r.dim:1d} {r.n:6d} {fmt(r.zero_order)} "
                         f"{fmt(r.linear_error)} {fmt(r.duality)} {fmt(r.conservation)} {fmt(r.flux_antisymmetry)} "
                         f"{order(r.order, 6)} {fmt(r.weak)} {order(r.weak_order, 7)}  {checks}")
        lines += [LEGEND, "all declared properties hold" if self.ok else "FAILED:\n  " + "\n  ".join(self.failures)]
        return "\n".join(lines)


def _inner(D: np.ndarray, g: np.ndarray, w: np.ndarray):
    """Per-component <D_a f, g>_h, and the scale sum_i w_i sum_a |D_a f_i g_i|."""
    return (w[:, None] * D * g[:, None]).sum(axis=0), float((w[:, None] * np.abs(D * g[:, None])).sum())


def interior_mask(p, margin: float, every_face: bool = False) -> np.ndarray:
    """Particles whose support does not reach a periodic face (where a linear field would jump); every_face: nor
    any other face (the rows whose support is complete)."""
    mask = np.ones(p.n, dtype=bool)
    for a in range(p.dim):
        if p.periodic[a] or every_face:
            lo, hi = p.box[a]
            xa = p.positions[:, a]
            mask &= (xa - lo > margin) & (hi - xa > margin)
    return mask


def observed_order(dxs, errs) -> float:
    """Least-squares slope of log(error) against log(dx) (nan for fewer than two levels)."""
    if len(errs) < 2 or min(errs) <= 0:
        return float("nan")
    return float(np.polyfit(np.log(dxs), np.log(errs), 1)[0])


def weighted_l2(err: np.ndarray, ref: np.ndarray, w: np.ndarray) -> float:
    return float(np.sqrt((w[:, None] * err**2).sum() / (w[:, None] * ref**2).sum()))


def _check_row(spec, row: VerifyRow, tol: dict, closed: bool, interior: tuple = ()) -> dict:
    """The verdict per property; `interior` names properties measured on the rows with a complete support only
    (judged as declared there, on any set)."""
    checks = {}

    def judge(prop: str, holds: bool):
        declared = getattr(spec, prop) and (closed or prop in interior or prop not in spec.closed_sets_only)
        if declared:
            return "ok" if holds else "FAIL"
        return "holds" if holds else "violated"

    checks["exact_constant"] = judge("exact_constant", row.zero_order <= tol["exact"])
    checks["exact_linear"] = judge("exact_linear", row.linear_error <= tol["exact"])
    checks["conservative"] = judge("conservative", row.conservation <= tol["conservation"])
    if spec.adjoint is not None:
        checks["adjoint"] = "ok" if row.duality is not None and row.duality <= tol["duality"] else "FAIL"
    if spec.flux_pair is not None:
        checks["flux_pair"] = "ok" if row.flux_antisymmetry <= tol["duality"] else "FAIL"
    return checks


def _test_functions(dim: int):
    """Smooth compactly supported bumps phi = (1 - |x - c|^2 / R^2)^4 inside the unit box: (centre, radius)."""
    cs = np.array([[0.47, 0.52, 0.49], [0.58, 0.41, 0.55], [0.4, 0.6, 0.45]])[:, :dim]
    return [(c, R) for c, R in zip(cs, (0.33, 0.27, 0.22))]


def _bump(x, c, R):
    s2 = np.sum((x - c) ** 2, axis=1) / R**2
    inside = s2 < 1.0
    phi = np.where(inside, (1.0 - s2) ** 4, 0.0)
    grad = np.where(inside[:, None], -8.0 * (x - c) / R**2 * ((1.0 - s2) ** 3)[:, None], 0.0)
    return phi, grad


@functools.cache
def _exact_weak(dim: int, c: tuple, R: float, points: int) -> np.ndarray:
    """int phi grad f over the bump's support box, Gauss-Legendre (f the smooth field of the unit box)."""
    xg, wg = np.polynomial.legendre.leggauss(points)
    axes = [0.5 * (2 * R) * xg + c[a] for a in range(dim)]
    mesh = np.stack([m.ravel() for m in np.meshgrid(*axes, indexing="ij")], axis=1)
    wts = np.prod(np.stack(np.meshgrid(*[wg * R] * dim, indexing="ij"), 0).reshape(dim, -1), axis=0)
    phi, _ = _bump(mesh, np.asarray(c), R)
    _, grad = smooth_field_at(mesh, np.array([[0.0, 1.0]] * dim))
    return (wts[:, None] * phi[:, None] * grad).sum(axis=0)


def weak_errors(p, D: np.ndarray, f: np.ndarray) -> tuple[float, float]:
    """(weak, weak_h) of a gradient D of the smooth field f on the set p (see the module docstring)."""
    w = p.volumes
    weak, weak_h = 0.0, 0.0
    for c, R in _test_functions(p.dim):
        phi, gphi = _bump(p.positions, c, R)
        got = (w[:, None] * phi[:, None] * D).sum(axis=0)
        exact = _exact_weak(p.dim, tuple(c), R, {1: 200, 2: 96, 3: 40}[p.dim])
        parts = -(w[:, None] * f[:, None] * gphi).sum(axis=0)
        weak = max(weak, float(np.linalg.norm(got - exact) / np.linalg.norm(exact)))
        weak_h = max(weak_h, float(np.linalg.norm(got - parts) / np.linalg.norm(parts)))
    return weak, weak_h


def flux_antisymmetry(ev: Evaluator, operator: str) -> float:
    """max_ij |A_ij + A_ji| / max_ij |A_ij| of an operator's flux pair gradient on the evaluator's set."""
    i, j, A = ev.flux_pairs(operator)
    key = i * ev.n + j  # sorted: the pairs come sorted by (i, j)
    partner = np.searchsorted(key, j * ev.n + i)
    if not np.array_equal(key[np.minimum(partner, len(key) - 1)], j * ev.n + i):
        return float("inf")  # a pair without its reverse: the neighbour relation is not symmetric
    scale = np.abs(A).max()
    return float(np.abs(A + A[partner]).max() / scale) if scale > 0 else 0.0


def verify_operator(name: str, sets=SETS, dims=(1, 2, 3), kernel: str = "wendland_c2", dtype: str = "float64",
                    device=None, levels: int = 3, seed: int = 1, full: bool = False) -> list[VerifyRow]:
    """The rows of one operator; the observed orders from `levels` refinements in 1-D and 2-D, in 3-D from two
    where ``full`` (the second 3-D level is the slow part of a verification: 8000 particles, row-sum solves),
    else none (the order is reported as NaN there; the properties are checked on every set all the same)."""
    spec = operator_info(name)
    if spec.adjoint is not None:
        operator_info(spec.adjoint)  # the declared partner must exist
    tol = TOLERANCES[dtype if dtype in TOLERANCES else "float64"]
    rows = []
    rng = np.random.default_rng(seed)
    for dim in dims:
        n0 = base_resolution(dim, kernel)
        for kind in sets:
            p = make_set(kind, n0, dim, seed=seed)
            ev = Evaluator(p, kernel, dtype, device)
            d1 = ev.gradient(np.ones(p.n), name)
            zero = float(np.max(np.linalg.norm(d1, axis=1) * p.h))
            a = rng.uniform(0.5, 1.5, dim) * rng.choice([-1, 1], dim)
            lin = ev.gradient(p.positions @ a + 0.7, name)
            # an operator exact for linear fields where its moments are solved (sphinx) is judged there on a
            # bounded set: on the rows whose support is complete
            interior = ("exact_linear",) if spec.exact_linear and "exact_linear" in spec.closed_sets_only else ()
            mask = interior_mask(p, 1.01 * ev.radius, every_face=bool(interior))
            lin_err = float(np.max(np.linalg.norm(lin[mask] - a, axis=1)) / np.linalg.norm(a)) if mask.any() else 0.0
            f = rng.standard_normal(p.n)
            g = rng.standard_normal(p.n)
            Df = ev.gradient(f, name)
            wv = p.volumes
            cons = float(np.linalg.norm((wv[:, None] * Df).sum(axis=0)) /
                         (wv[:, None] * np.linalg.norm(Df, axis=1)[:, None]).sum())
            dual = None
            if spec.adjoint is not None:
                Dsg = ev.gradient(g, spec.adjoint)
                left, scale = _inner(Df, g, wv)
                right, _ = _inner(Dsg, f, wv)
                dual = float(np.abs(left + right).sum() / scale)
            flux = flux_antisymmetry(ev, name) if spec.flux_pair is not None else None
            fb = ev.info(name).fallbacks
            # convergence on a smooth field at fixed h/dx: pointwise (weighted L2) and weak
            errs, weak, weak_h, dxs = [], [], [], []
            for lev in range(levels if dim < 3 else (2 if full else 1)):
                nl = n0 * 2**lev
                pl = p if lev == 0 else make_set(kind, nl, dim, seed=seed + lev)
                evl = ev if lev == 0 else Evaluator(pl, kernel, dtype, device)
                fs, gs = smooth_field(pl)
                Ds = evl.gradient(fs, name)
                errs.append(weighted_l2(Ds - gs, gs, pl.volumes))
                we, wh = weak_errors(pl, Ds, fs)
                weak.append(we)
                weak_h.append(wh)
                dxs.append(1.0 / nl)
            order = observed_order(dxs, errs)
            row = VerifyRow(name, kind, dim, p.n, zero, lin_err, dual, cons, order, flux, weak[0], weak_h[0],
                            observed_order(dxs, weak), errs, weak, fb)
            row.checks = _check_row(spec, row, tol, closed=all(p.periodic), interior=interior)
            rows.append(row)
    return rows


def verify(operators=None, sets=SETS, dims=(1, 2, 3), kernel: str = "wendland_c2", dtype: str = "float64",
           device=None, levels: int = 3, seed: int = 1, full: bool = False) -> VerifyReport:
    """Verify the declared properties of the named operators (all registered ones by default); full: also the
    observed orders in 3-D (a second, larger 3-D set per operator and set kind).

    Returns a :class:`~warp_sph.tools.verify.VerifyReport` (``.table()`` to print, ``.rows`` as data, ``.ok``)."""
    if operators is None:
        operators = operator_names()
    elif isinstance(operators, str):
        operators = [operators]
    for name in operators:
        operator_info(name)
    get_kernel(kernel)
    dtype = resolve_dtype(dtype)
    device = resolve_device(device)
    for s in sets:
        if s not in SETS:
            raise unknown_name("verification set", s, SETS)
    if smoke_steps():  # WARP_SPH_SMOKE: two refinement levels
        levels = min(levels, 2)
    rows = []
    for name in operators:
        rows.extend(verify_operator(name, sets, dims, kernel, dtype, device, levels, seed, full))
    return VerifyReport(rows, kernel, dtype, device, TOLERANCES[dtype])
