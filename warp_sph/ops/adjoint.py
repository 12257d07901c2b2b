# NOTE: no `from __future__ import annotations` here: Warp must evaluate kernel annotations.
"""Adjoints of operator evaluations: d(loss)/d(field values, positions, h, volumes) for any registered operator.

For a loss L with cotangent c = dL/d(D f) (what the caller's loss makes of the operator's output),
:func:`operator_vjp` returns c . d(D f)/d(input) for every input of the evaluation, computed with ``wp.Tape``
through the backward-enabled variants of the factory's passes (``differentiable=True``: memoised apart from the
forward kernels, which keep ``enable_backward=False``). Everything the operator's value depends on is on the tape:

* the pair terms of the plugin (no code in the plugin: the factory's pair context is differentiated);
* the correction matrices B = M^-1 of renormalised operators, M built from the positions, h and volumes;
* grad h of the Lacome family where the particles do not carry it: the ``grad_h_operator`` gradient of h (with its
  own correction matrix), so dL/dh includes what h does through grad h;
* the row-sum correction q of the consistent operators, by the implicit-function theorem: q solves F(q, theta) = 0
  (F_i = w_i sum_j w_j A_ij on the solved rows), so dL/dtheta = dL/dtheta|_q - lambda . dF/dtheta|_q with
  M lambda = dL/dq, M = dF/dq the (symmetric) system matrix: one more CG solve with the same kernels, no
  differentiation through the iterations.

Not differentiated, by construction (stated, not hidden): the neighbour set (the backward pass replays the pairs of
the forward one; the kernels vanish with their first derivative at the support, so the value is C1 across a change
of pairs), the fallback of B to the identity (a switch: B = I has zero derivative; a particle within
``switch_tol`` of a threshold is refused, since there is no derivative there), and the choice of the rows the
row-sum correction solves for (the Shepard test of truncated supports: a switch as well).
"""

import time
from dataclasses import dataclass, field

import numpy as np
import warp as wp

from ..base.errors import ConvergenceError, InputError
from .moment_kernels import refuse_undifferentiable
from .passes import correction_ad_args, correction_kernel, gradient_args, gradient_kernel
from .rowsum import SolveReport
from .rowsum_kernels import residual_args, residual_kernel
from .spec import operator_info


@dataclass
class Adjoints:
    """The result of a vector-Jacobian product of one operator evaluation, numpy arrays in the caller's order.

    value: the operator's output D(f) (as ``Evaluator.gradient``); values: dL/df, shaped like f; positions:
    dL/dx (N, d); h: dL/dh (N,) (through grad h too where it is estimated from h); volumes: dL/dw (N,);
    grad_h: dL/d(grad h) (N, d) where the particles carry grad h (an input then), else None; fallbacks: particles
    whose correction matrix is the identity (zero derivative of B there); row_sum: the adjoint solve of the
    row-sum correction (None for operators without it); tape_bytes: (bytes of the arrays the tapes hold — inputs,
    ingredients, outputs —, bytes of their gradients); Warp's backward replays the pairs, so nothing per pair is
    stored; seconds: {"forward": recording the evaluation (ingredients and solves
    included), "backward": the adjoint passes and solves}, synchronised."""

    value: np.ndarray
    values: np.ndarray
    positions: np.ndarray
    h: np.ndarray
    volumes: np.ndarray
    grad_h: np.ndarray = None
    fallbacks: int = 0
    row_sum: SolveReport = None
    tape_bytes: tuple = (0, 0)
    seconds: dict = field(default_factory=dict)


class _Implicit:
    """A barrier of the chain: the adjoint of a row-sum solve (see the module docstring)."""

    def __init__(self, solver, q_var, F, tol, maxiter, name):
        self.solver, self.q_var, self.F, self.tol, self.maxiter, self.name = solver, q_var, F, tol, maxiter, name
        self.report = None

    def backward(self):
        lam, self.report = self.solver.adjoint_solve(self.q_var.grad, self.tol, self.maxiter)
        if not self.report.converged:
            raise ConvergenceError(f"{self.name}: the adjoint row-sum solve did not converge: relative residual "
                                   f"{self.report.residual:.3g} after {self.report.iterations} CG iterations; "
                                   f"raise row_sum_maxiter")
        self.F.grad.assign(wp.array(-lam.numpy(), dtype=lam.dtype, device=lam.device))


class _Chain:
    """Tapes in recording order, separated by implicit-solve barriers; backward runs them in reverse."""

    def __init__(self):
        self.segments = [wp.Tape()]

    @property
    def tape(self):
        return self.segments[-1]

    def barrier(self, node):
        self.segments.append(node)
        self.segments.append(wp.Tape())

    def backward(self):
        for s in reversed(self.segments):
            s.backward()

    def nbytes(self) -> tuple:
        """(bytes of the arrays the tapes read and write, bytes of their gradients)."""
        return tape_nbytes(s for s in self.segments if isinstance(s, wp.Tape))


def tape_nbytes(tapes) -> tuple:
    """(bytes of the distinct arrays the tapes' launches read and write, struct fields included, bytes of their
    gradients)."""
    seen, grads = {}, {}

    def visit(a):
        if isinstance(a, wp.array):
            if a.ptr is not None:
                seen[(a.ptr, a.capacity)] = a.capacity
            if a.grad is not None and a.grad.ptr is not None:
                grads[(a.grad.ptr, a.grad.capacity)] = a.grad.capacity
        elif wp._src.types.is_struct(a):
            for name in a._cls.vars:
                visit(getattr(a, name))

    for tape in tapes:
        for launch in tape.launches:
            if not callable(launch):
                for a in list(launch[3]) + list(launch[4]):
                    visit(a)
    return int(sum(seen.values())), int(sum(grads.values()))


class _Recorder:
    """The backward-enabled evaluation of one operator on one Evaluator's set: differentiable copies of the set's
    arrays (slot order) and the ingredients (grad h, B, q) recorded on a chain of tapes, memoised per evaluation."""

    def __init__(self, ev, switch_tol: float):
        self.ev = ev
        self.switch_tol = float(switch_tol)
        self.x = wp.clone(ev.x, requires_grad=True)
        self.h = wp.clone(ev.h, requires_grad=True)
        self.w = wp.clone(ev.w, requires_grad=True)
        self.gh_given = wp.clone(ev._grad_h, requires_grad=True) if ev._grad_h_given else None
        self.chain = _Chain()
        self._gh = None
        self._B: dict = {}
        self._q: dict = {}
        self.fallbacks: dict = {}
        self.implicit = []

    def launch(self, kernel, args):
        with self.chain.tape:
            kernel.launch(self.ev.grid, self.x, self.h, args)

    def grad_h(self):
        if self.gh_given is not None:
            return self.gh_given
        if self._gh is None:
            n = self.ev.n
            out = self.apply(operator_info(self.ev.grad_h_operator), self.h.reshape((n, 1)), True)
            self._gh = out.reshape((n,))
        return self._gh

    def correction(self, form: str, use_gh: bool):
        key = (form, use_gh)
        if key not in self._B:
            ev = self.ev
            T = ev.scalar_type
            a = correction_ad_args(ev.dtype)()
            a.w = self.w
            a.grad_h = self.grad_h() if use_gh else ev._no_vec
            a.det_min, a.cond_max, a.lam_min = T(ev.det_min), T(ev.cond_max), T(ev.surface_lambda)
            a.B = wp.zeros(ev.n, dtype=ev.mat_type, device=ev.device, requires_grad=True)
            a.flag = wp.zeros(ev.n, dtype=wp.int32, device=ev.device)
            a.margin = wp.zeros(ev.n, dtype=T, device=ev.device)
            k = correction_kernel(ev.kernel, ev.dim, ev.periodic, ev.dtype, form, use_gh, ev.reorder,
                                          surface=ev.surface_lambda > 0.0, differentiable=True)
            self.launch(k, a)
            margin = a.margin.numpy().astype(np.float64)
            k_min = int(np.argmin(margin))
            if margin[k_min] < self.switch_tol:
                user = int(ev._order[k_min]) if ev._order is not None else k_min
                raise InputError(
                    f"particle {user} sits on the switch of the correction-matrix fallback (|det M|, its condition "
                    f"number or lambda_min(sym M) within a relative {margin[k_min]:.2g} of det_min, cond_max or "
                    f"surface_lambda): B jumps there and has no derivative; move the threshold (Evaluator(det_min=, "
                    f"cond_max=, surface_lambda=)) or the particle")
            self.fallbacks[key] = int(np.count_nonzero(a.flag.numpy()))
            self._B[key] = a.B
        return self._B[key]

    def row_sum(self, spec):
        key = spec.flux_pair
        if key not in self._q:
            ev = self.ev
            use_gh = spec.needs_grad_h
            B = self.correction(spec.pair_gradient, use_gh) if spec.needs_correction else ev._no_mat
            gh = self.grad_h() if use_gh else ev._no_vec
            # the forward solve of the Evaluator (memoised there: the same set, the same q; ConvergenceError if
            # it does not converge) — the tape's copies of the arrays hold the same values
            ev.row_sum(spec.name)
            solver = ev._rowsum[key][0]
            r = residual_args(ev.dtype)()
            r.w, r.grad_h, r.B, r.q, r.mask = self.w, gh, B, solver.q, solver.mask
            r.out = wp.zeros(ev.n, dtype=ev.vec_type, device=ev.device, requires_grad=True)
            self.launch(residual_kernel(spec.name, ev.kernel, ev.dim, ev.periodic, ev.dtype, ev.reorder), r)
            q_var = wp.clone(solver.q, requires_grad=True)
            node = _Implicit(solver, q_var, r.out, None, ev.row_sum_maxiter, spec.name)
            self.implicit.append(node)
            self.chain.barrier(node)
            self._q[key] = q_var
        return self._q[key]

    def apply(self, spec, f, with_grad_h: bool):
        """out (N, k) vec3 <- the operator applied to f (N, k), recorded on the chain."""
        ev = self.ev
        use_gh = spec.needs_grad_h and with_grad_h
        a = gradient_args(ev.dtype)()
        a.w = self.w
        a.grad_h = self.grad_h() if use_gh else ev._no_vec
        a.B = self.correction(spec.pair_gradient, use_gh) if spec.needs_correction else ev._no_mat
        a.q = self.row_sum(spec) if spec.needs_row_sum else ev._no_vec
        K = f.shape[1]
        a.f = f
        a.out = wp.zeros((ev.n, K), dtype=ev.vec_type, device=ev.device, requires_grad=True)
        k = gradient_kernel(spec.name, ev.kernel, ev.dim, ev.periodic, ev.dtype, K, with_grad_h,
                                    differentiable=True, ordered=ev.reorder)
        self.launch(k, a)
        return a.out


def _finite(name: str, a: np.ndarray, n: int) -> None:
    if not np.all(np.isfinite(a)):
        bad = int(np.argwhere(~np.isfinite(a.reshape(n, -1)))[0][0])
        raise InputError(f"{name} contain non-finite entries (first at particle {bad})")


def operator_vjp(ev, operator: str, values, cotangent, with_grad_h: bool = True,
                 switch_tol: float = 1e-9) -> Adjoints:
    """c . d(D f)/d(inputs) for the operator D on the Evaluator's set (see the module docstring): values (N,) or
    (N, k), cotangent shaped like the output ((N, d) or (N, k, d)), numpy in the caller's order."""
    spec = operator_info(operator)
    refuse_undifferentiable(spec.name)
    n, d = ev.n, ev.dim
    v = np.asarray(values, dtype=np.float64)
    if v.ndim not in (1, 2) or v.shape[0] != n:
        raise InputError(f"values must be shaped ({n},) or ({n}, k) to match the particles; got {np.shape(values)}")
    _finite("values", v, n)
    scalar = v.ndim == 1
    K = 1 if scalar else v.shape[1]
    shape = (n, d) if scalar else (n, K, d)
    c = np.asarray(cotangent, dtype=np.float64)
    if c.shape != shape:
        raise InputError(f"cotangent must be shaped like the operator's output {shape} (dL/d(D f) of your loss); "
                         f"got {c.shape}")
    _finite("cotangent", c, n)
    t0 = time.perf_counter()
    rec = _Recorder(ev, switch_tol)
    f = wp.array(np.ascontiguousarray(ev.to_internal(v.reshape(n, K)), dtype=ev.np_dtype), dtype=ev.scalar_type,
                 device=ev.device, requires_grad=True)
    out = rec.apply(spec, f, with_grad_h)
    wp.synchronize_device(ev.device)
    t1 = time.perf_counter()
    value = ev.to_user(out.numpy()[:, :, :d].astype(np.float64))
    seed = np.zeros((n, K, 3), dtype=ev.np_dtype)
    seed[:, :, :d] = ev.to_internal(c.reshape(n, K, d))
    out.grad.assign(wp.array(seed, dtype=ev.vec_type, device=ev.device))
    nbytes = rec.chain.nbytes()
    t2 = time.perf_counter()
    rec.chain.backward()
    wp.synchronize_device(ev.device)
    t3 = time.perf_counter()
    user = ev.to_user
    fb = sum(rec.fallbacks.values())
    return Adjoints(
        value=value[:, 0, :] if scalar else value,
        values=user(f.grad.numpy().astype(np.float64))[:, 0] if scalar else user(f.grad.numpy().astype(np.float64)),
        positions=user(rec.x.grad.numpy()[:, :d].astype(np.float64)),
        h=user(rec.h.grad.numpy().astype(np.float64)),
        volumes=user(rec.w.grad.numpy().astype(np.float64)),
        grad_h=user(rec.gh_given.grad.numpy()[:, :d].astype(np.float64)) if rec.gh_given is not None else None,
        fallbacks=fb,
        row_sum=rec.implicit[0].report if rec.implicit else None,
        tape_bytes=nbytes,
        seconds={"forward": t1 - t0, "backward": t3 - t2},
    )
