"""The shallow-water solver: the device state of one run and its right-hand side (docs/theory.md §4).

``rates()`` is one evaluation: ghost particles refreshed from their mothers, the MUSCL slopes (order 2), then the
pair-flux loop. The integrator (forward Euler at order 1, SSP-RK2 at order 2) advances the conserved w h, w q (and
w, x for moving particles) through the state vector; ``after_update()`` derives h and q and, for moving particles,
refreshes the geometry (neighbours, correction matrices, grad h).
"""

from __future__ import annotations

import functools

import numpy as np
import warp as wp

from warp_sph.plugin import (DeviceClock, FailureRecord, InputError, NeighbourGrid, Pipeline, RowSumSolver, Solver,
                             StateVar, StateVector, correction_args, correction_kernel, get_kernel, gradient_args,
                             gradient_kernel, init, numpy_dtype, operator_info, pair_counts, resolve_device,
                             resolve_dtype, warp_types)

from . import passes
from .adjoint import ShallowWaterAdjoint
from .monitors import front_excess, initial_signal, sw_monitors
from .setup import DIMENSIONS

#: the default tolerance of the row-sum solve (max_i |rho_i| h_i), parameter row_sum_tol = 0
ROW_SUM_TOL = {"float64": 1e-12, "float32": 1e-5}

#: the default failure threshold of the row residual on moving (Lagrangian) particles
ROW_SUM_MOVING_TOL = 1e-4
#: what a run declares of its flux operator's first moment sum_j w_j x_ji A_ij (the wave speed's factor)
FIRST_MOMENT = {
    "moments": "solved for (first-moment correction, regularised least squares): the floor of per-particle "
               "smoothing lengths removed (docs/validation.md §1.3)",
    True: "renormalised: exact on a lattice; where each particle's h differs, (B_i + B_j)/2 leaves a first-moment "
          "error that does not fall under refinement (use consistent_linear there)",
    False: "uncorrected: 1.010 on the 1-D lattice at h = 1.3 dx (Wendland C2), waves about 1 % fast, an error "
           "that does not fall under refinement (docs/validation.md); use renormalised_conservative, "
           "lacome_consistent or consistent_linear for convergence",
}


class ShallowWaterSolver(Solver):
    integrators = ("euler", "ssp_rk2")

    def __init__(self, case, params: dict, ops: dict):
        init()
        order = int(params["order"])
        super().__init__(case, params, ops, resolve_device(params["device"]), resolve_dtype(params["dtype"]),
                         "euler" if order == 1 else "ssp_rk2")
        self.setup = setup = case.setup(params)
        form = params["form"]
        self.dry_at_start = bool(setup.h.min() <= float(params["h_dry"]))
        if form == "auto":  # wet/dry needs the hydrostatic reconstruction
            form = "hydrostatic" if (self.dry_at_start or params["flux_function"] == "hll") else "wb_x"
        self.form = form
        self.lagrangian = bool(params["lagrangian"])
        if self.lagrangian and np.ptp(setup.Z) > 0:
            raise InputError("lagrangian=True over a varying bed is not supported (the bed would have to be "
                             "re-sampled at the moving particles each step); use lagrangian=False")
        self.T, self.vec, self.mat = warp_types(self.dtype)
        self.g = float(params["g"])
        self.h_dry = float(params["h_dry"])
        self.order = order
        self.spec = operator_info(ops["flux"])
        self.kname = params["kernel"]
        self._particles()
        self._passes()
        self._work_arrays()
        self._integration()
        self._args()
        self._pipelines()
        self.load([*self.geometry_steps.kernels(), *self.rhs.kernels(), *self.step_end.kernels(), self.derive,
                   self.ghost_mirror, *self.clock.kernels, *self.state_vector.kernels()])
        self.geometry()
        self.fallbacks = int(self.flag.numpy()[: self.n].sum()) if self.correction is not None else 0
        self.out_fields = [f.strip() for f in str(params["output_fields"]).split(",") if f.strip()]

    def _particles(self) -> None:
        """Fluid particles and their mirror ghosts within reach of each non-periodic end, and the grid."""
        setup, device, T = self.setup, self.device, self.T
        npt = numpy_dtype(self.dtype)
        support = get_kernel(self.kname).support
        self.nf = nf = setup.x.size
        self.particles = nf
        reach = 1.05 * support * float(setup.ell.max())
        if self.lagrangian:
            reach *= 2.0
        mother, kind, mirror, value = [], [], [], []
        if not setup.periodic:
            lo, hi = setup.domain
            for side, wall, sel, val in (("left", lo, np.nonzero(setup.x - lo < reach)[0], setup.left_value),
                                         ("right", hi, np.nonzero(hi - setup.x < reach)[0], setup.right_value)):
                k = passes.BOUNDARIES[getattr(setup, side)]
                for m in sel:
                    mother.append(m)
                    kind.append(k)
                    mirror.append(wall)
                    value.append(val)
        self.ng = ng = len(mother)
        self.n = n = nf + ng
        pad = lambda a: np.concatenate([a, np.zeros(ng)]) if ng else a  # noqa: E731
        x3 = np.zeros((n, 3))
        x3[:nf, 0] = setup.x
        if ng:
            x3[nf:, 0] = 2 * np.asarray(mirror) - setup.x[mother]
        sl = np.concatenate([setup.ell, setup.ell[mother]]) if ng else setup.ell
        arr = lambda a, dt=T: wp.array(np.asarray(a).astype(npt), dtype=dt, device=device)  # noqa: E731
        self.x = arr(x3, self.vec)
        self.w = arr(pad(setup.w))
        self.h = arr(sl)  # smoothing lengths
        self.Z = arr(pad(setup.Z))
        self.depth = arr(pad(setup.h))
        self.discharge = arr(pad(setup.q))
        self.wh = arr(pad(setup.w * setup.h))
        self.wq = arr(pad(setup.w * setup.q))
        self.mother = wp.array(np.asarray(mother, dtype=np.int32), dtype=wp.int32, device=device)
        self.kind = wp.array(np.asarray(kind, dtype=np.int32), dtype=wp.int32, device=device)
        self.mirror = arr(np.asarray(mirror, dtype=np.float64))
        self.value = arr(np.asarray(value, dtype=np.float64))
        box = [setup.domain] if setup.periodic else None
        extent = np.array([[x3[:, 0].min() - reach, x3[:, 0].max() + reach]])
        self.grid = NeighbourGrid(self.x, 1, support * float(sl.max()), support, box, (setup.periodic,), self.dtype,
                                  device, extent=extent, search=str(self.params["neighbour_search"]))

    def _passes(self) -> None:
        params, kname, dtype, order, spec = self.params, self.kname, self.dtype, self.order, self.spec
        (self.derive, self.ghosts, self.ghost_slopes, self.ghost_geometry, self.health, pack_Hq,
         self.pack_slope, pack_Hu) = passes.elementwise_kernels(dtype)
        variable = params["reconstruct"]
        if variable == "auto":
            variable = "velocity" if self.form == "hydrostatic" else "discharge"
        self.variable = variable if order == 2 else "discharge"
        self.limiter = params["limiter"]
        if self.limiter == "auto":  # measured per form (docs/validation.md §1.3, §1.2): superbee where the water
            # meets a dry bed (the thin tip of a wet/dry front), mc elsewhere in the hydrostatic form, minmod in wb_x
            self.limiter = "minmod" if self.form == "wb_x" else "superbee" if self.dry_at_start else "mc"
        self.pack_Hq = pack_Hu if self.variable == "velocity" else pack_Hq
        self.pair_fluxes = passes.flux_kernel(spec.name, kname, dtype, self.setup.periodic, self.form,
                                        params["flux_function"], order, self.lagrangian, self.limiter,
                                        self.variable)
        periodic = (self.setup.periodic,)
        rec = operator_info(self.operators["reconstruction"])
        self.muscl_gradients = gradient_kernel(rec.name, kname, 1, periodic, dtype, 2) if order == 2 else None
        ghop = operator_info(params["grad_h_operator"])
        # the correction matrix of the mean-h gradient (reconstruction, grad h estimate, mean-h flux operators) and,
        # for an own-h flux operator that reads one, that of its own (Lacome) pair gradient with grad h
        own_B = spec.needs_correction and spec.pair_gradient == "own_h"
        needs_corr = (spec.needs_correction and not own_B) or (order == 2 and rec.needs_correction) or \
            (spec.needs_grad_h and ghop.needs_correction)
        self.correction = correction_kernel(kname, 1, periodic, dtype, "mean_h", False) if needs_corr else None
        self.grad_h_pass = gradient_kernel(ghop.name, kname, 1, periodic, dtype, 1) if spec.needs_grad_h else None
        self.correction_own_h = correction_kernel(kname, 1, periodic, dtype, "own_h", spec.needs_grad_h) \
            if own_B else None
        self.ghost_mirror = passes.ghost_mirror_kernel(dtype)

    def _work_arrays(self) -> None:
        n, device, T, vec, mat, order = self.n, self.device, self.T, self.vec, self.mat, self.order
        zeros = lambda dt=T: wp.zeros(n, dtype=dt, device=device)  # noqa: E731
        self.B = wp.zeros(n if self.correction is not None else 1, dtype=mat, device=device)
        self.B_op = wp.zeros(n, dtype=mat, device=device) if self.correction_own_h is not None else self.B
        self.flag = wp.zeros(n, dtype=wp.int32, device=device)
        self.grad_h = wp.zeros(n if self.grad_h_pass is not None else 1, dtype=vec, device=device)
        self.grad_h2 = wp.zeros((n, 1), dtype=vec, device=device) if self.grad_h_pass is not None else None
        self.slope2 = wp.zeros((n, 2), dtype=vec, device=device) if order == 2 else None
        self.slope = wp.zeros(n if order == 2 else 1, dtype=vec, device=device)
        self.Hq = wp.zeros((n, 2), dtype=T, device=device) if order == 2 else None
        self.d_wh, self.d_wq, self.d_w, self.radius = zeros(), zeros(), zeros(), zeros()
        self.transport = zeros(vec)
        self.no_vec = wp.zeros(1, dtype=vec, device=device)
        self.rowsum = None
        self.row_sum_report = None
        if self.spec.needs_row_sum:  # fluid rows solved for where the support is complete; ghosts mirror mothers
            self.rowsum = RowSumSolver(self.spec.name, self.kname, 1, (self.setup.periodic,), self.dtype, self.grid,
                                       self.x, self.h, self.w, surface_threshold=float(self.params["row_sum_surface"]),
                                       rows=self.nf, mirror_of=self.mother if self.ng else None,
                                       moment_mu=float(self.params["moment_mu"]))
            given = float(self.params["row_sum_tol"])
            self.row_sum_tol = given or ROW_SUM_TOL[self.dtype]
            # moving particles: a fixed number of warm-started iterations per right-hand side, checked against
            # row_sum_tol (default ROW_SUM_MOVING_TOL: a zero-order residual of 1e-4 / h is far below the scheme's
            # error, and the warm start does not reach the fixed set's 1e-12 in a few iterations)
            self.rowsum.tol = (given or ROW_SUM_MOVING_TOL) if self.lagrangian else 1e3 * self.row_sum_tol
            self.row_sum_maxiter = 5000
            self.row_sum_iterations = int(self.params["row_sum_iterations"]) or (80 if self.spec.needs_moments else 20)

    def _integration(self) -> None:
        params, nf = self.params, self.nf
        self.cfl = float(params["cfl"]) if params["cfl"] else (0.9 if self.order == 1 else 0.45)
        self.clock = DeviceClock(self.dtype, self.device, nf, "max", self.cfl, float(params["dt_max"]), 0.0,
                                 float(params["t_end"]))
        self.failures = FailureRecord(self.dtype, self.device, nf)
        svars = [StateVar("wh", self.wh, self.d_wh, rows=nf), StateVar("wq", self.wq, self.d_wq, rows=nf)]
        if self.lagrangian:
            svars += [StateVar("w", self.w, self.d_w, rows=nf),
                      StateVar("x", self.x, self.transport, rows=nf, kind="vec")]
        self.state_vector = StateVector(self.dtype, self.device, self.clock, svars)
        self.state = {"m": self.wh, "p": self.wq, "w": self.w, "x": self.x, "h": self.depth, "q": self.discharge}
        if self.lagrangian and self.rowsum is not None:  # the warm start of the next solve: a restart continues it
            self.state["row_sum_q"] = self.rowsum.q
        self._q_restored = False

    def _args(self) -> None:
        T = self.T
        a = self.flux_args = passes.flux_args(self.dtype)()
        a.w, a.grad_h, a.B, a.Z, a.depth, a.discharge = self.w, self.grad_h, self.B_op, self.Z, self.depth, \
            self.discharge
        a.q = self.rowsum.q if self.rowsum is not None else self.no_vec
        a.slope, a.g, a.h_dry = self.slope, T(self.g), T(self.h_dry)
        a.d_wh, a.d_wq, a.d_w, a.radius, a.transport = self.d_wh, self.d_wq, self.d_w, self.radius, self.transport
        c = self.correction_args = correction_args(self.dtype)()
        c.w, c.grad_h, c.det_min, c.cond_max, c.B, c.flag = self.w, self.no_vec, T(1e-6), T(1e3), self.B, self.flag
        if self.correction_own_h is not None:
            c = self.correction_own_h_args = correction_args(self.dtype)()
            c.w, c.grad_h, c.det_min, c.cond_max, c.B, c.flag = self.w, self.grad_h, T(1e-6), T(1e3), self.B_op, \
                self.flag
        if self.grad_h_pass is not None:
            g = self.grad_h_args = gradient_args(self.dtype)()
            g.w, g.grad_h, g.B, g.q, g.f, g.out = self.w, self.no_vec, self.B, self.no_vec, \
                self.h.reshape((self.n, 1)), self.grad_h2
        if self.muscl_gradients is not None:
            r = self.muscl_args = gradient_args(self.dtype)()
            r.w, r.grad_h, r.B, r.q, r.f, r.out = self.w, self.no_vec, self.B, self.no_vec, self.Hq, self.slope2

    # ------------------------------------------------------------------------------------ the pipelines

    def _pipelines(self) -> None:
        """The geometry of the current positions (``geometry_steps``: ghosts, neighbours, correction matrices, grad h,
        the row-sum correction; once on fixed particles, after every update on moving ones), the right-hand side
        (``rhs``: MUSCL gradients, the pair fluxes) and the end of a step (``step_end``: the health check)."""
        n, nf, ng, T = self.n, self.nf, self.ng, self.T
        ghosts = [nf, self.mother, self.kind, self.mirror, self.value, self.x, self.Z, self.depth, self.discharge,
                  self.w, T(self.g)]
        g = self.geometry_steps = Pipeline(self.grid, self.x, self.h, self.device)
        g.launch("ghosts", self.ghosts, ng, ghosts, when=ng > 0, listed=False)
        g.build_grid()
        g.gather("correction matrix", self.correction, self.correction_args, None)
        if self.grad_h_pass is not None:
            grad_h, grad_h2 = self.grad_h, self.grad_h2.reshape((n,))
            g.gather("grad h", self.grad_h_pass, self.grad_h_args, None)
            g.call("grad h", lambda: wp.copy(grad_h, grad_h2))
        g.launch("ghost geometry", self.ghost_geometry, ng,
                 [nf, self.mother, self.grad_h, self.B, int(self.grad_h_pass is not None),
                  int(self.correction is not None)],
                 when=ng > 0 and (self.correction is not None or self.grad_h_pass is not None), listed=False)
        if self.correction_own_h is not None:
            g.gather("correction matrix (own h)", self.correction_own_h, self.correction_own_h_args, None)
            g.call("correction matrix (own h)", lambda: self._mirror(with_q=False), listed=False)
        g.call("row-sum correction", self._row_sum, self.rowsum.kernels if self.rowsum else (),
               when=self.rowsum is not None)
        r = self.rhs = Pipeline(self.grid, self.x, self.h, self.device)
        # moving particles refreshed their ghosts in geometry() after the last update
        r.launch("ghosts", self.ghosts, ng, ghosts, when=ng > 0 and not self.lagrangian, listed=False)
        if self.order == 2:
            pack = [self.depth, self.discharge, self.Z] + ([T(self.h_dry)] if self.variable == "velocity" else [])
            r.launch("MUSCL gradients", self.pack_Hq, n, pack + [self.Hq])
            r.gather("MUSCL gradients", self.muscl_gradients, self.muscl_args, None)
            r.launch("MUSCL gradients", self.pack_slope, n, [self.slope2, self.slope])
            r.launch("MUSCL gradients", self.ghost_slopes, ng, [nf, self.mother, self.kind, self.slope], when=ng > 0)
        r.gather("pair fluxes", self.pair_fluxes, self.flux_args, (0, nf))
        e = self.step_end = Pipeline(self.grid, self.x, self.h, self.device)
        e.launch("health", self.health, nf, [T(float(self.params["fail_depth_below"])), self.depth, self.discharge,
                                             self.w, self.clock.clock, self.clock.counter, *self.failures.arrays],
                 listed=False)
        if self.rowsum is not None and self.lagrangian:
            rs, clock, failures = self.rowsum, self.clock, self.failures
            e.call("row-sum check", lambda: rs.check(clock, failures, nf), listed=False)

    # ----------------------------------------------------------------------------- the right-hand side

    def geometry(self) -> None:
        """Neighbours, correction matrices, grad h and the row-sum correction for the current positions."""
        self.geometry_steps.run()

    def _mirror(self, with_q: bool) -> None:
        if self.ng:
            q = self.rowsum.q if self.rowsum is not None else self.no_vec
            with_q = (2 if self.spec.needs_moments else 1) if with_q else 0
            wp.launch(self.ghost_mirror, dim=self.ng, inputs=[self.nf, self.mother, self.B_op, q,
                                                              int(self.correction_own_h is not None), with_q],
                      device=self.device)

    def _row_sum(self) -> None:
        """The row-sum correction of the flux operator: solved to tolerance on fixed particles (once), a fixed
        number of warm-started device iterations on moving ones (checked by the health kernel)."""
        rs = self.rowsum
        if self._q_restored:  # a restart: q is the checkpoint's, solved for these positions at its last step
            self._q_restored = False
            self.row_sum_report = self.row_sum_report or "restored"
            self._mirror(with_q=True)
            return
        if self.lagrangian and self.row_sum_report is not None:  # warm-started from the last right-hand side
            rs.update(self.grad_h, self.B_op, self.row_sum_iterations, after_apply=lambda: self._mirror(with_q=True))
            return
        rep = rs.solve(self.grad_h, self.B_op, self.row_sum_tol, self.row_sum_maxiter,
                       after_apply=lambda: self._mirror(with_q=True))
        if not rep.usable:
            raise rep.refusal(self.spec.name, self.row_sum_tol, "row_sum_tol", "loosen row_sum_tol or check the set "
                              "for isolated particles")
        self.row_sum_report = rep

    def rates(self) -> None:
        self.rhs.run()

    def choose_dt(self) -> None:
        self.clock.choose(self.radius)

    def after_update(self) -> None:
        wp.launch(self.derive, dim=self.nf, inputs=[self.wh, self.wq, self.w, self.T(self.h_dry), self.depth,
                                                    self.discharge], device=self.device)
        if self.lagrangian:
            self.geometry()

    def end_of_step(self) -> None:
        self.step_end.run()

    def after_restore(self, t: float) -> None:
        if self.lagrangian or self.correction is not None or self.grad_h_pass is not None or self.rowsum is not None:
            self._q_restored = self.lagrangian and self.rowsum is not None
            self.geometry()

    def adjoint_model(self) -> ShallowWaterAdjoint:
        """The step model of a differentiable run on this set-up (warp_sph.adjoint_run.gradient_of_run)."""
        return ShallowWaterAdjoint(self)

    def dt_particle(self) -> int:
        return int(np.argmax(self.radius.numpy()[: self.nf]))

    # -------------------------------------------------------------------------------- what is reported

    def record(self) -> dict:
        nf, h_dry = self.nf, self.h_dry
        hh = self.depth.numpy()[:nf].astype(np.float64)
        qq = self.discharge.numpy()[:nf].astype(np.float64)
        ZZ = self.Z.numpy()[:nf].astype(np.float64)
        u = np.where(hh > h_dry, qq / np.where(hh > h_dry, hh, 1.0), 0.0)
        c = self.clock.clock.numpy()
        H0 = self.setup.H0
        wet = hh > h_dry
        dev = float(np.abs((hh + ZZ - H0)[wet]).max()) if (H0 is not None and wet.any()) else float("nan")
        ww = self.w.numpy()[:nf].astype(np.float64)
        xx = self.x.numpy()[:nf, 0].astype(np.float64)
        t = float(c[0])
        return {"t": t, "mass": float(np.sum(self.wh.numpy()[:nf].astype(np.float64))),
                "momentum": float(np.sum(self.wq.numpy()[:nf].astype(np.float64))),
                "max_velocity": float(np.abs(u).max()), "max_surface_deviation": dev, "dt": float(c[2]),
                "min_depth": float(hh.min()),
                "energy": float(np.sum(ww * hh * (0.5 * u * u + self.g * (0.5 * hh + ZZ)))),
                **front_excess(self._signal, xx, hh, t)}

    def monitors(self) -> list:
        """The shallow-water accuracy monitors (schemes/shallow_water/monitors.py, docs/monitors.md)."""
        return sw_monitors(self.setup, self.dtype, self._signal)

    @functools.cached_property
    def _signal(self):
        return initial_signal(self.setup, self.g, self.h_dry)

    def fields(self) -> dict:
        nf, h_dry = self.nf, self.h_dry
        hh = self.depth.numpy()[:nf].astype(np.float64)
        qq = self.discharge.numpy()[:nf].astype(np.float64)
        ZZ = self.Z.numpy()[:nf].astype(np.float64)
        return {"x": self.x.numpy()[:nf, 0].astype(np.float64), "depth": hh, "discharge": qq,
                "velocity": np.where(hh > h_dry, qq / np.where(hh > h_dry, hh, 1.0), 0.0), "surface": hh + ZZ,
                "bed": ZZ, "weight": self.w.numpy()[:nf].astype(np.float64),
                "smoothing_length": self.setup.ell.copy()}

    def dimensions(self) -> dict:
        return DIMENSIONS

    def snapshot_fields(self) -> dict:
        return {k: v for k, v in self.fields().items() if k == "x" or not self.out_fields or k in self.out_fields}

    def summary(self, res) -> dict:
        pairs = int(pair_counts(self.grid, self.x, self.h).numpy()[: self.nf].astype(np.int64).sum()) \
            if res.status == "ok" else -1
        corrected = self.correction is not None or self.correction_own_h is not None
        terms = [t for t, on in (("correction matrix", corrected), ("grad h", self.grad_h_pass is not None),
                                 ("row-sum correction", self.rowsum is not None),
                                 ("first-moment correction", self.spec.needs_moments),
                                 ("MUSCL reconstruction", self.order == 2), ("moving particles", self.lagrangian))
                 if on]
        return {"dim": 1, "pairs": pairs, "form": self.form, "flux_function": self.params["flux_function"],
                "order": self.order, "lagrangian": self.lagrangian,
                "muscl": f"{self.limiter} limiter on (H, {'u' if self.variable == 'velocity' else 'q'})"
                if self.order == 2 else "none (order 1)",
                "pair_gradient": f"{self.spec.name}.flux_pair ({self.spec.pair_gradient})", "terms": terms,
                "passes": self.geometry_steps.names() + self.rhs.names(), "ghost_particles": self.ng,
                "correction_fallbacks": self.fallbacks, "cfl": self.cfl,
                "flux_first_moment": FIRST_MOMENT["moments" if self.spec.needs_moments else
                                                  bool(self.spec.needs_correction)]}


def build(case, params: dict, ops: dict) -> ShallowWaterSolver:
    return ShallowWaterSolver(case, params, ops)
