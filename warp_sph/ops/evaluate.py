"""Operator evaluation: numpy in, numpy out at the edge, Warp arrays inside.

:class:`Evaluator` keeps one particle set on a device with its neighbour grid, correction matrices and grad h,
so that several operators (and an operator and its adjoint) are evaluated on exactly the same data;
:func:`gradient` is the one-call form.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import warp as wp

from ..base.config import init, numpy_dtype, resolve_device, resolve_dtype
from ..base.errors import InputError, check_support
from ..base.types import warp_types
from ..kernels import get_kernel
from ..neighbours.gather import pair_counts, pair_list
from ..neighbours.nlist import NeighbourGrid
from ..neighbours.order import CellOrder
from ..particles import Particles
from .adjoint import Adjoints, operator_vjp
from .moment_kernels import moment_regularisation
from .passes import (FALLBACK_SURFACE, correction_args, correction_kernel, flux_pair_kernel, gradient_args,
                     gradient_kernel)
from .rowsum import RowSumSolver, SolveReport
from .spec import operator_info

#: the skin of an Evaluator's neighbour list (a fraction of the search radius): the set does not move, so any
#: margin holds every pair; a small one keeps the rows short
STATIC_LIST_SKIN = 1e-3


@dataclass
class GradientInfo:
    """What an evaluation used, reported beside its result."""

    operator: str
    kernel: str
    dtype: str
    device: str
    fallbacks: int  # particles whose correction matrix fell back to the identity
    grad_h: str  # "given", "estimated (<operator>)" or "not used"
    row_sum: SolveReport | None = None  # the row-sum solve of a row-sum corrected operator


class Evaluator:
    """A particle set resident on one device, ready for repeated operator evaluation.

    det_min and cond_max guard the correction matrix: B_i falls back to the identity where ``|det M1_i| <= det_min``
    or its Frobenius condition number is >= cond_max (counted per form). surface_lambda > 0 also falls back where
    the particle's support is truncated, Marrone et al.'s indicator lambda_min(sym M1_i) < surface_lambda (about
    0.5 on a flat free surface, 0.97 inside at h = 1.3 dx): what the wcsph scheme does at a free surface
    (``free_surface_mask`` shows those particles).

    reorder (default True): the set is stored sorted by grid cell (:class:`~warp_sph.neighbours.CellOrder`) and
    the kernels run over it in slot order, which is what makes a GPU gather coalesce. numpy in / numpy out
    (``gradient``, ``pairs``, ``fallback_mask``) stays in the caller's particle order; Warp arrays handed to
    ``launch`` and the device arrays (``x``, ``grad_h()``) are in slot order: make them with ``device_values`` /
    ``output`` and convert with ``to_internal`` / ``to_user``. reorder=False keeps the caller's order and iterates
    through the grid's point ids.

    Row-sum corrected operators (``lacome_consistent``): the correction is solved to row_sum_tol (max_i of the
    residual ``|sum_j w_j A_ij| h_i``; default 1e-12 in float64, 1e-5 in float32) within row_sum_maxiter CG iterations,
    else ConvergenceError. Rows of particles whose Shepard sum is below surface_threshold (a truncated support) are
    left free; default 0 on sets periodic on every axis (every row solved for), else 0.8. Operators with the
    first-moment correction (``consistent_linear``) solve their moments first, in least squares regularised by
    moment_mu (default 1e-2; the report's moment_residual says what is left, :class:`~warp_sph.plugin.RowSumSolver`).

    neighbour_list (default False): the passes iterate a per-particle list of the neighbours, filled once from the
    grid (the set does not move), instead of walking the grid's cells: the same pairs in the same order (results
    bit for bit the grid's), fewer candidates tested (in 2-D ~24 instead of ~61 per particle, in 3-D ~90 instead of
    ~480) at 4 B per slot (~40 slots per particle in 2-D, ~142 in 3-D); worth it where one set is evaluated many
    times (a study of operators, an iterative solve). Where the list does not fit it falls back to the grid with a
    warning (``grid.list_summary()``).

    cell_divisions (default 1): grid cells per search radius along each axis (2: cells of half the radius, fewer
    candidates tested; the pairs never depend on it).

    neighbour_search (default "hashgrid"): Warp's ``wp.HashGrid``, or "cells", the library's own grid (the same
    pairs in the same order: bit-identical results; bench/README.md compares their speed).

    differentiable (default False): also offer :meth:`vjp`, the adjoint of an evaluation (d loss / d values,
    positions, h, volumes) through backward-enabled variants of the passes, compiled on first use and memoised
    apart from the forward kernels (``gradient`` and ``launch`` run the same forward kernels either way). See
    docs/differentiable.md for what is differentiated and what is not (the neighbour set, the fallback switches)."""

    def __init__(self, particles: Particles, kernel: str = "wendland_c2", dtype="float64", device=None,
                 det_min: float = 1e-6, cond_max: float = 1e3, grad_h_operator: str = "renormalised",
                 reorder: bool = True, row_sum_tol: float | None = None, row_sum_maxiter: int = 5000,
                 surface_threshold: float | None = None, surface_lambda: float = 0.0, differentiable: bool = False,
                 neighbour_list: bool = False, moment_mu: float = 1e-2, cell_divisions: int = 1,
                 neighbour_search: str = "hashgrid"):
        if not isinstance(differentiable, (bool, np.bool_)):
            raise InputError(f"differentiable must be True or False, got {differentiable!r}")
        self.differentiable = bool(differentiable)
        if not isinstance(particles, Particles):
            raise InputError("particles must be a warp_sph.Particles (build one with warp_sph.Particles(...) "
                             "or a generator such as warp_sph.lattice)")
        self.kernel = get_kernel(kernel).name
        self.dtype = resolve_dtype(dtype)
        self.device = resolve_device(device)
        spec = operator_info(grad_h_operator)
        if spec.needs_grad_h:
            raise InputError(f"grad_h_operator {grad_h_operator!r} itself needs grad h; use one that does not, "
                             f"such as 'renormalised'")
        self.grad_h_operator = grad_h_operator
        self.det_min = float(det_min)
        self.cond_max = float(cond_max)
        if not 0.0 <= float(surface_lambda) <= 1.0:
            raise InputError(f"surface_lambda must lie in [0, 1] (0: no free-surface fallback), got {surface_lambda}")
        self.surface_lambda = float(surface_lambda)
        init()
        self.particles = particles
        self.n, self.dim = particles.n, particles.dim
        self.periodic = tuple(particles.periodic)
        T, vec, mat = warp_types(self.dtype)
        self.scalar_type, self.vec_type, self.mat_type = T, vec, mat
        self.np_dtype = numpy_dtype(self.dtype)
        self.x = wp.array(self._pad(particles.positions), dtype=vec, device=self.device)
        self.w = wp.array(particles.volumes.astype(self.np_dtype), dtype=T, device=self.device)
        self.h = wp.array(particles.h.astype(self.np_dtype), dtype=T, device=self.device)
        self._grad_h_given = particles.grad_h is not None
        self._grad_h = (wp.array(self._pad(particles.grad_h), dtype=vec, device=self.device)
                        if self._grad_h_given else None)
        self._no_vec = wp.zeros(1, dtype=vec, device=self.device)
        self._no_mat = wp.zeros(1, dtype=mat, device=self.device)
        support = get_kernel(self.kernel).support
        check_support(particles.h, particles.volumes ** (1.0 / particles.dim), support)
        self.radius = support * float(particles.h.max())
        if not isinstance(neighbour_list, (bool, np.bool_)):
            raise InputError(f"neighbour_list must be True or False, got {neighbour_list!r}")
        self.grid = NeighbourGrid(self.x, self.dim, self.radius, support, particles.box, self.periodic, self.dtype,
                                  self.device, skin=STATIC_LIST_SKIN if neighbour_list else 0.0,
                                  cell_divisions=cell_divisions, search=neighbour_search)
        self.reorder = bool(reorder)
        self._order = None
        self._cells = None
        if self.reorder:
            arrays = {"x": (self.x, "vec"), "w": (self.w, "scalar"), "h": (self.h, "scalar")}
            if self._grad_h_given:
                arrays["grad_h"] = (self._grad_h, "vec")
            self._cells = CellOrder(self.grid, arrays)
            self._cells.apply(self.x)
            self._order = self._cells.order_numpy()  # sorted once: kept on the host
        self.grid.build(self.x)
        self._B: dict = {}
        self._flags: dict = {}
        self.fallbacks: dict = {}
        self.row_sum_tol = float(row_sum_tol if row_sum_tol is not None else
                                 (1e-12 if self.dtype == "float64" else 1e-5))
        self.row_sum_maxiter = int(row_sum_maxiter)
        self.moment_mu = moment_regularisation(moment_mu)
        self.surface_threshold = float(surface_threshold if surface_threshold is not None else
                                       (0.0 if all(self.periodic) else 0.8))
        self._rowsum: dict = {}  # flux-pair func -> (solver, report)

    def to_internal(self, a: np.ndarray) -> np.ndarray:
        """Rows in the caller's particle order -> rows in slot order (the order of the device arrays)."""
        return a if self._cells is None else self._cells.to_internal(np.asarray(a), self._order)

    def to_user(self, a: np.ndarray) -> np.ndarray:
        """Rows in slot order -> rows in the caller's particle order."""
        return a if self._cells is None else self._cells.to_user(np.asarray(a), self._order)

    def _pad(self, a: np.ndarray) -> np.ndarray:
        out = np.zeros((a.shape[0], 3), dtype=self.np_dtype)
        out[:, : a.shape[1]] = a
        return out

    def device_values(self, values) -> wp.array:
        """Field values (N,) or (N, k) in the caller's order -> a (N, k) device array in slot order."""
        v = np.asarray(values, dtype=np.float64).reshape(self.n, -1)
        return wp.array(np.ascontiguousarray(self.to_internal(v), dtype=self.np_dtype), dtype=self.scalar_type,
                        device=self.device)

    def output(self, components: int = 1) -> wp.array:
        """A zeroed (N, k) device array of vec3 for ``launch`` to write into."""
        return wp.zeros((self.n, components), dtype=self.vec_type, device=self.device)

    def clear(self) -> None:
        """Forget the correction matrices and an estimated grad h (they are rebuilt on the next use)."""
        self._B.clear()
        self._flags.clear()
        self.fallbacks.clear()
        self._rowsum.clear()
        if not self._grad_h_given:
            self._grad_h = None

    # ------------------------------------------------------------------------------------ ingredients

    def correction(self, form: str = "mean_h", with_grad_h: bool = False):
        """Correction matrices B_i for one pair-gradient form (memoised) and the fallback count."""
        key = (form, with_grad_h)
        if key not in self._B:
            a = correction_args(self.dtype)()
            a.w = self.w
            a.grad_h = self.grad_h() if with_grad_h else self._no_vec
            a.det_min, a.cond_max = self.scalar_type(self.det_min), self.scalar_type(self.cond_max)
            a.lam_min = self.scalar_type(self.surface_lambda)
            a.B = wp.zeros(self.n, dtype=self.mat_type, device=self.device)
            a.flag = wp.zeros(self.n, dtype=wp.int32, device=self.device)
            k = correction_kernel(self.kernel, self.dim, self.periodic, self.dtype, form, with_grad_h,
                                          self.reorder, surface=self.surface_lambda > 0.0)
            k.launch(self.grid, self.x, self.h, a)
            self._B[key] = a.B
            self._flags[key] = a.flag
            self.fallbacks[key] = int(np.count_nonzero(a.flag.numpy()))
        return self._B[key], self.fallbacks[key]

    def fallback_mask(self, form: str = "mean_h", with_grad_h: bool = False) -> np.ndarray:
        """Boolean (N,), in the caller's order: True where B_i fell back to the identity."""
        self.correction(form, with_grad_h)
        return self.to_user(self._flags[(form, with_grad_h)].numpy().astype(bool))

    def free_surface_mask(self, form: str = "mean_h", with_grad_h: bool = False) -> np.ndarray:
        """Boolean (N,), in the caller's order: True where B_i fell back to the identity because the support is
        truncated (surface_lambda > 0)."""
        self.correction(form, with_grad_h)
        return self.to_user(self._flags[(form, with_grad_h)].numpy() == FALLBACK_SURFACE)

    def grad_h(self):
        """grad h per particle (a Warp array in slot order): the given one, else the `grad_h_operator` gradient
        of h (memoised)."""
        if self._grad_h is None:
            out = self.output(1)
            self.launch(self.grad_h_operator, self.h.reshape((self.n, 1)), out)
            self._grad_h = out.reshape((self.n,))
        return self._grad_h

    def row_sum(self, operator: str):
        """The row-sum correction q of an operator that reads it (a Warp array in slot order) and the report of its
        solve (memoised per flux pair gradient: the weak and strong forms share one)."""
        spec = operator_info(operator)
        if not spec.needs_row_sum:
            raise InputError(f"operator {operator!r} has no row-sum correction")
        key = spec.flux_pair
        if key not in self._rowsum:
            use_gh = spec.needs_grad_h
            B = self.correction(spec.pair_gradient, use_gh)[0] if spec.needs_correction else self._no_mat
            gh = self.grad_h() if use_gh else self._no_vec
            solver = RowSumSolver(operator, self.kernel, self.dim, self.periodic, self.dtype, self.grid, self.x,
                                  self.h, self.w, self.surface_threshold, self.reorder, moment_mu=self.moment_mu)
            report = solver.solve(gh, B, self.row_sum_tol, self.row_sum_maxiter)
            if not report.usable:
                raise report.refusal(operator, self.row_sum_tol, "row_sum_tol", "raise row_sum_maxiter, loosen "
                                     "row_sum_tol, or check the set for isolated particles")
            self._rowsum[key] = (solver, report)
        solver, report = self._rowsum[key]
        return solver.q, report

    def grad_h_source(self) -> str:
        """Where the smoothing-length gradient comes from: "given" (the particles carry it) or "estimated
        (OPERATOR)" (computed with that operator applied to h)."""
        return "given" if self._grad_h_given else f"estimated ({self.grad_h_operator})"

    # -------------------------------------------------------------------------------------- launching

    def kernel_for(self, operator: str, components: int = 1, with_grad_h: bool = True):
        """The compiled gradient kernel of `operator` for this set's kernel, dimension, periodicity, dtype and
        order, for fields of `components` components (see :func:`~warp_sph.plugin.gradient_kernel`)."""
        return gradient_kernel(operator, self.kernel, self.dim, self.periodic, self.dtype, components,
                                       with_grad_h, ordered=self.reorder)

    def args(self, operator: str, f, out, with_grad_h: bool = True):
        """The argument struct of one operator's gradient pass (building B and grad h first where needed)."""
        spec = operator_info(operator)
        use_gh = spec.needs_grad_h and with_grad_h
        a = gradient_args(self.dtype)()
        a.w = self.w
        a.grad_h = self.grad_h() if use_gh else self._no_vec
        a.B = self.correction(spec.pair_gradient, use_gh)[0] if spec.needs_correction else self._no_mat
        a.q = self.row_sum(operator)[0] if spec.needs_row_sum else self._no_vec
        a.f, a.out = f, out
        return a

    def launch(self, operator: str, f, out, with_grad_h: bool = True) -> None:
        """out (N, k) vec3 <- operator applied to f (N, k), all Warp arrays on this device in slot order
        (``device_values``, ``output``); no host sync once the ingredients (B, grad h) exist."""
        a = self.args(operator, f, out, with_grad_h)
        self.kernel_for(operator, f.shape[1], with_grad_h).launch(self.grid, self.x, self.h, a)

    def gradient(self, values, operator: str = "classic", with_grad_h: bool = True):
        """D(values): (N, d) for values (N,), (N, k, d) for values (N, k)."""
        spec = operator_info(operator)
        v = np.asarray(values, dtype=np.float64) if not isinstance(values, np.ndarray) else values
        if v.ndim not in (1, 2) or v.shape[0] != self.n:
            raise InputError(f"values must be shaped ({self.n},) or ({self.n}, k) to match the particles; "
                             f"got {np.shape(values)}")
        if not np.all(np.isfinite(v)):
            bad = int(np.argwhere(~np.isfinite(v.reshape(self.n, -1)))[0][0])
            raise InputError(f"values contain non-finite entries (first at particle {bad})")
        scalar = v.ndim == 1
        f = self.device_values(v)
        out = self.output(f.shape[1])
        self.launch(spec.name, f, out, with_grad_h)
        g = self.to_user(out.numpy()[:, :, : self.dim].astype(np.float64))
        return g[:, 0, :] if scalar else g

    def vjp(self, values, cotangent, operator: str = "classic", with_grad_h: bool = True,
            switch_tol: float = 1e-9) -> Adjoints:
        """The adjoint of one evaluation D(values): for a loss L whose derivative with respect to the output is
        ``cotangent`` (shaped like ``gradient(values, operator)``: (N, d), or (N, k, d)), an
        :class:`~warp_sph.ops.adjoint.Adjoints` with dL/d(values), dL/d(positions), dL/dh, dL/d(volumes) (and
        dL/d(grad h) where the particles carry it), numpy in the caller's order, and the output itself
        (``.value``). Needs ``differentiable=True``.

        The neighbour set is held fixed (the pairs of this set); the correction matrices, an estimated grad h and
        the row-sum correction (by its implicit adjoint, one more CG solve) are differentiated. A particle whose
        correction matrix lies within a relative switch_tol of a fallback threshold is refused (no derivative
        there); particles that fell back to B = I contribute B's zero derivative (``Adjoints.fallbacks``)."""
        if not self.differentiable:
            raise InputError("this Evaluator was built without differentiable=True, so it compiles no backward "
                             "kernels; build it with warp_sph.Evaluator(particles, ..., differentiable=True)")
        return operator_vjp(self, operator_info(operator).name, values, cotangent, with_grad_h, switch_tol)

    def flux_pairs(self, operator: str):
        """The antisymmetric pair gradient A_ij (the ``flux_pair``) of a conservative operator for every
        interacting pair, in the caller's numbering: (i, j, A (P, d)), sorted by (i, j)."""
        spec = operator_info(operator)
        if spec.flux_pair is None:
            raise InputError(f"operator {operator!r} declares no flux pair gradient")
        counts = self.pair_counts().astype(np.int64)
        k, Args = flux_pair_kernel(operator, self.kernel, self.dim, self.periodic, self.dtype, self.reorder)
        total = int(counts.sum())
        a = Args()
        a.w = self.w
        a.grad_h = self.grad_h() if spec.needs_grad_h else self._no_vec
        a.B = self.correction(spec.pair_gradient, spec.needs_grad_h)[0] if spec.needs_correction else self._no_mat
        a.q = self.row_sum(operator)[0] if spec.needs_row_sum else self._no_vec
        a.offset = wp.array(np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int32), device=self.device)
        a.partner = wp.zeros(max(total, 1), dtype=wp.int32, device=self.device)
        a.out = wp.zeros(max(total, 1), dtype=self.vec_type, device=self.device)
        k.launch(self.grid, self.x, self.h, a)
        i = np.repeat(np.arange(self.n), counts)
        j = a.partner.numpy()[:total].astype(np.int64)
        A = a.out.numpy()[:total, : self.dim].astype(np.float64)
        if self._order is not None:
            i, j = self._order[i], self._order[j]
        order = np.lexsort((j, i))
        return i[order], j[order], A[order]

    def info(self, operator: str, with_grad_h: bool = True) -> GradientInfo:
        """The :class:`GradientInfo` of the evaluations of `operator` so far: correction-matrix fallbacks, where
        grad h came from, the row-sum solve's report."""
        spec = operator_info(operator)
        use_gh = spec.needs_grad_h and with_grad_h
        fb = self.fallbacks.get((spec.pair_gradient, use_gh), 0) if spec.needs_correction else 0
        rs = self._rowsum[spec.flux_pair][1] if spec.needs_row_sum and spec.flux_pair in self._rowsum else None
        return GradientInfo(spec.name, self.kernel, self.dtype, self.device, fb,
                            self.grad_h_source() if use_gh else "not used", rs)

    def pair_counts(self) -> np.ndarray:
        """Interacting neighbours per particle, in slot order (numpy)."""
        return pair_counts(self.grid, self.x, self.h).numpy()

    def pairs(self):
        """All interacting ordered pairs (i, j) in the caller's numbering, sorted, as numpy arrays."""
        i, j = pair_list(self.grid, self.x, self.h)
        if self._order is None:
            return i, j
        i, j = self._order[i], self._order[j]
        order = np.lexsort((j, i))
        return i[order], j[order]


def gradient(particles: Particles, values, operator: str = "classic", kernel: str = "wendland_c2",
             dtype="float64", device=None, return_info: bool = False, differentiable: bool = False, **options):
    """The particle approximation of the gradient of `values` with a registered operator.

    Returns a numpy array (N, d) for values (N,), (N, k, d) for values (N, k); with return_info, also a
    :class:`GradientInfo` (correction-matrix fallbacks, where grad h came from). Fallbacks are never
    silent: a warning says how many particles used the identity.

    differentiable=True returns (result, vjp[, info]) instead: ``vjp(cotangent)`` (cotangent = dL/d(result),
    shaped like result) gives the :class:`~warp_sph.ops.adjoint.Adjoints` of this evaluation — dL/d(values),
    dL/d(positions), dL/dh, dL/d(volumes) — see :meth:`Evaluator.vjp`."""
    operator_info(operator)  # unknown names fail before anything is allocated
    get_kernel(kernel)
    ev = Evaluator(particles, kernel, dtype, device, differentiable=differentiable, **options)
    result = ev.gradient(values, operator)
    info = ev.info(operator)
    if info.fallbacks:
        warnings.warn(f"{operator}: {info.fallbacks} of {ev.n} particles have a singular or ill-conditioned "
                      f"correction matrix and use the identity instead", RuntimeWarning, stacklevel=2)
    if ev.differentiable:
        frozen = np.array(values, dtype=np.float64, copy=True)

        def vjp(cotangent) -> Adjoints:
            return ev.vjp(frozen, cotangent, operator)

        return (result, vjp, info) if return_info else (result, vjp)
    return (result, info) if return_info else result
