"""The SPH-ALE solver: the device state of one run and its right-hand side (docs/theory.md §3.5).

``rates()`` is one evaluation: neighbours, EOS, the Adami wall state (the wcsph wall pass), the correction matrix,
grad h and row-sum correction where the flux operator reads them, the MUSCL gradients (order 2), then the Riemann
pair-flux loop. The integrator advances x (with the transport velocity v0 = u), the volumes w, the masses w rho and
the momenta w rho u through the state vector; ``after_update()`` derives rho, u and p.
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from warp_sph.plugin import (CellOrder, DeviceClock, FailureRecord, InputError, Pipeline, RowSumSolver, StateVar,
                             StateVector, check_choice, check_support, correction_kernel, get_kernel, gradient_args,
                             gradient_kernel, laplacian_info, moment_args, moment_array, moment_kernel, numpy_dtype,
                             operator_info, require_flux_pair)

from ..tank.elementwise import diagnostics_kernel, elementwise_kernels, eos_kernel
from ..tank.physics import AUX_GRADIENT
from ..tank.setup import WCSPHSetup
from ..tank.shifting import shifting_args, shifting_kernel, surface_indicator_kernel
from ..tank.solver import ROW_SUM_START_TOL, TankSolver
from ..tank.walls import wall_args, wall_kernel
from . import passes
from .riemann import SOLVERS

#: the case terms the scheme does not use, with the reason (recorded in the run summary)
NOT_USED = {"artificial_viscosity": "replaced by the Riemann solver's dissipation",
            "diffusion_molteni": "replaced by the Riemann solver's mass-flux dissipation",
            "diffusion_antuono": "replaced by the Riemann solver's mass-flux dissipation",
            "summation_density": "the density is m / w of the evolving mass and volume"}


def check_operators(ops: dict, params: dict) -> None:
    """The flux operator must declare an antisymmetric pair gradient (its flux_pair), as in the shallow-water
    scheme; the reconstruction gradient must not need grad h; the viscosity Laplacian must be symmetric."""
    check_support(float(params["h_factor"]), 1.0, get_kernel(params["kernel"]).support, "every particle")
    require_flux_pair(ops["flux"], "sph_ale", "mass and momentum",
                      "'conservative', 'renormalised_conservative', 'lacome' or 'lacome_consistent'")
    rec = operator_info(ops["reconstruction"])
    if rec.needs_grad_h or rec.needs_row_sum:
        raise InputError(f"reconstruction operator {rec.name!r} needs grad h or a row-sum correction; use "
                         f"'renormalised' (exact for linear fields) or 'classic'")
    visc = laplacian_info(ops["viscosity"])
    if not visc.symmetric:
        raise InputError(f"viscosity Laplacian {visc.name!r} is not symmetric: the viscous forces would not "
                         f"conserve momentum; use 'morris' or 'morris_normalised'")
    check_choice("integrator", params["integrator"], SPHALESolver.integrators)
    check_choice("riemann", params["riemann"], SOLVERS)
    check_choice("order", params["order"], (1, 2))
    check_choice("limiter", params["limiter"], passes.LIMITERS)
    check_choice("dissipation", params["dissipation"], passes.DISSIPATIONS)


class SPHALESolver(TankSolver):
    # position Verlet is left out: its drift x^{n+1} = x_1/2 + dt/2 u^{n+1} needs the new velocity as a state
    # array, and SPH-ALE's velocity is derived (P/m) after the update, not advanced
    integrators = ("predictor_corrector", "rk4", "ssp_rk2", "euler")

    def _prepare(self) -> None:
        if not isinstance(self.setup, WCSPHSetup):
            raise InputError(f"case {self.case.name!r} hands the sph_ale scheme a {type(self.setup).__name__}; it runs "
                             f"the cases of the wcsph scheme (their WCSPHSetup)")
        self.spec = operator_info(self.operators["flux"])
        self.order = int(self.params["order"])

    def _extra_kernels(self) -> list:
        return [self.derive]  # after_update's: the velocity and pressure from the advanced mass, momentum, volume

    # ------------------------------------------------------------------------------------------- set-up

    def _particles(self) -> None:
        setup, device, T, vec = self.setup, self.device, self.T, self.vec
        npt = numpy_dtype(self.dtype)
        K, xs, vs, pad = self._layout()
        dim, nf, nw, n, dx, hf, hval = self.dim, self.nf, self.nw, self.n, self.dx, self.hf, self.hval
        rho = np.concatenate([setup.fluid_rho, np.full(nw, setup.rho0)])
        vol = np.full(n, dx**dim)
        if setup.fluid_m is not None:  # the case's masses and densities give the volumes
            vol[:nf] = setup.fluid_m / setup.fluid_rho
        hs = np.full(n, hval)
        if setup.variable_h:  # h_i = h_factor w_i^(1/d), fixed (from the initial volume)
            hs[:nf] = hf * vol[:nf] ** (1.0 / dim)
        mass = vol * rho
        arr = lambda a, dt=T: wp.array(np.ascontiguousarray(a).astype(npt), dtype=dt, device=device)  # noqa: E731
        self.x = arr(pad(xs), vec)
        self.v = arr(pad(vs), vec)
        self.rho = arr(rho - setup.rho0)
        self.w = arr(vol)
        self.m = arr(mass)
        self.P = arr(pad(vs) * mass[:, None], vec)
        self.h = arr(hs)
        self.p = wp.zeros(n, dtype=T, device=device)
        self.wall_v = wp.zeros(n, dtype=vec, device=device)
        self._wall_normals(pad)
        self.case_terms = setup.terms()
        self.terms = tuple(t for t in self.case_terms if t not in NOT_USED)
        self.ignored = {t: NOT_USED[t] for t in self.case_terms if t in NOT_USED}
        self._domain(xs, K, float(hs.max()))

    def _physics(self) -> None:
        self._set_physics(0.0, 0.0)  # no artificial viscosity or density diffusion: the Riemann fluxes dissipate

    def _passes(self) -> None:
        params, kname, dim, dtype, periodic, terms, spec = self.params, self.kname, self.dim, self.dtype, \
            self.periodic, self.terms, self.spec
        visc = laplacian_info(self.operators["viscosity"])
        mirror = params["wall_mirror"]
        why = self._not_free_slip(terms, normals=True)
        if mirror == "auto":
            mirror = "pair" if why else "normal"
        self.wall_mirror = mirror
        if mirror == "normal" and why:
            raise InputError(f"wall_mirror=normal reflects the velocity across the walls' normals at free-slip walls, "
                             f"but this case {why}; use wall_mirror=pair")
        self.riemann_fluxes = passes.flux_kernel(spec.name, kname, dim, dtype, periodic, terms, params["riemann"],
                                                 self.order, params["limiter"], params["dissipation"], visc.name,
                                                 self.setup.shifting, mirror)
        # delta+ shifting as a transport velocity (quasi-Lagrangian ALE): the wcsph shifting pass with the time scale
        # tau = 0.25 h / c0 in place of dt, du = dx_shift / tau (its 0.2 dx cap per tau: |du| <= 0.8 dx c0 / h)
        self.shifting = shifting_kernel(kname, dim, dtype, periodic, self.setup.free_surface) \
            if self.setup.shifting else None
        self.surface_indicator = surface_indicator_kernel(kname, dim, dtype, periodic) \
            if self.setup.shifting and self.setup.free_surface else None  # the band without the shift's normal part
        self.laplacian_moments = moment_kernel(visc.name, kname, dim, periodic, dtype, ordered=True) \
            if visc.normalised and "laminar_viscosity" in terms else None
        (_, _, self.copy_vec, _, self.health) = elementwise_kernels(dtype, dim, periodic)
        self.eos = eos_kernel(dtype, self.setup.gamma)
        self.derive, self.pack_muscl = passes.elementwise_kernels(dtype)
        self.wall_state = wall_kernel(kname, dim, dtype, periodic, "gravity" in terms) if self.nw else None
        rec = operator_info(self.operators["reconstruction"])
        self.muscl_gradients = gradient_kernel(rec.name, kname, dim, periodic, dtype, 4, ordered=True) \
            if self.order == 2 else None
        own_B = spec.needs_correction and spec.pair_gradient == "own_h"
        mean_B = (spec.needs_correction and not own_B) or (self.order == 2 and rec.needs_correction) \
            or spec.needs_grad_h
        surface = float(params["surface_lambda"]) > 0.0
        self.correction = correction_kernel(kname, dim, periodic, dtype, ordered=True, surface=surface) \
            if mean_B else None
        self.correction_own_h = correction_kernel(kname, dim, periodic, dtype, "own_h", True, ordered=True,
                                                  surface=surface) if own_B else None
        self.grad_h_pass = gradient_kernel(AUX_GRADIENT, kname, dim, periodic, dtype, 1, ordered=True) \
            if spec.needs_grad_h else None
        self.diagnostics = diagnostics_kernel(dtype)

    def _work_arrays(self) -> None:
        n, device, T, vec, mat = self.n, self.device, self.T, self.vec, self.mat
        self.dm = wp.zeros(n, dtype=T, device=device)
        self.dP = wp.zeros(n, dtype=vec, device=device)
        self.dw = wp.zeros(n, dtype=T, device=device)
        self.transport = wp.zeros(n, dtype=vec, device=device)
        self.bound = wp.zeros(n, dtype=T, device=device)
        self.B = wp.zeros(n if self.correction is not None else 1, dtype=mat, device=device)
        self.B_op = wp.zeros(n, dtype=mat, device=device) if self.correction_own_h is not None else self.B
        self.flag = wp.zeros(n, dtype=wp.int32, device=device)
        self.grad_h = wp.zeros(n if self.grad_h_pass is not None else 1, dtype=vec, device=device)
        self.grad_h2 = wp.zeros((n, 1), dtype=vec, device=device) if self.grad_h_pass is not None else None
        self.muscl_fields = wp.zeros((n, 4), dtype=T, device=device) if self.muscl_gradients is not None else None
        self.slope = wp.zeros((n if self.muscl_gradients is not None else 1, 4), dtype=vec, device=device)
        self.no_vec = wp.zeros(1, dtype=vec, device=device)
        self.shift = wp.zeros(n if self.shifting is not None else 1, dtype=vec, device=device)
        # walls stay 0
        self.surf = wp.zeros(n if self.surface_indicator is not None else 1, dtype=wp.int32, device=device)
        self.tau = 0.25 * self.hval / self.setup.c0
        self.tau_clock = wp.array(np.array([0.0, self.tau, self.tau, 0.0]).astype(numpy_dtype(self.dtype)), dtype=T,
                                  device=device)
        self.lap_n = moment_array(self.operators["viscosity"], n if self.laplacian_moments is not None else 1,
                                  self.dtype, device)
        self._diagnostic_arrays()
        self.rowsum = None
        if self.spec.needs_row_sum:
            self.rowsum = RowSumSolver(self.spec.name, self.kname, self.dim, self.periodic, self.dtype, self.grid,
                                       self.x, self.h, self.w, surface_threshold=float(self.params["row_sum_surface"]),
                                       ordered=True, rows=self.nf)
            self.rowsum.tol = float(self.params["row_sum_tol"])

    def _integration(self) -> None:
        params, nf, dtype, device = self.params, self.nf, self.dtype, self.device
        self.clock = DeviceClock(dtype, device, nf, "min", float(params["cfl"]), float(params["dt_max"]), 1.1,
                                 float(params["t_end"]))
        self.failures = FailureRecord(dtype, device, nf)
        self.state_vector = StateVector(dtype, device, self.clock, [
            StateVar("x", self.x, self.transport, "positions", nf, "vec", self.periodic, (self.lo, self.L)),
            StateVar("w", self.w, self.dw, "fields", nf, "scalar"),
            StateVar("m", self.m, self.dm, "fields", nf, "scalar"),
            StateVar("P", self.P, self.dP, "fields", nf, "vec")])
        arrays = {"x": (self.x, "vec"), "v": (self.v, "vec"), "rho": (self.rho, "scalar"), "w": (self.w, "scalar"),
                  "m": (self.m, "scalar"), "P": (self.P, "vec"), "h": (self.h, "scalar"), "p": (self.p, "scalar"),
                  "wall_v": (self.wall_v, "vec"), "wall_n": (self.wall_n, "vec"), "dm": (self.dm, "scalar"),
                  "dP": (self.dP, "vec"), "dw": (self.dw, "scalar"), "transport": (self.transport, "vec"),
                  "bound": (self.bound, "scalar")}
        if self.rowsum is not None:
            arrays.update(self.rowsum.cell_arrays())
        self.cells = CellOrder(self.grid, arrays, split=nf)
        self.state = {"x": self.x, "v": self.v, "rho_dev": self.rho, "w": self.w, "m": self.m, "P": self.P,
                      "h": self.h, "bound": self.bound, "order": self.cells.order, **self.grid.list_state()}
        if self.rowsum is not None:
            self.state["row_sum_q"] = self.rowsum.q
        self.chunk = chunk = max(1, int(params["diag_every"]))
        self.reorder_chunks = max(1, int(params["reorder_every"]) // chunk) if int(params["reorder_every"]) > 0 else 0

    def _args(self) -> None:
        T = self.T
        tensor = laplacian_info(self.operators["viscosity"]).tensor
        a = self.flux_args = passes.flux_args(self.dtype, tensor)()
        a.nf, a.phys, a.w, a.v, a.rho, a.p = self.nf, self.phys, self.w, self.v, self.rho, self.p
        a.grad_h, a.B, a.lap_n, a.wall_v, a.slope, a.h = self.grad_h, self.B_op, self.lap_n, self.wall_v, \
            self.slope, self.h
        a.wall_n = self.wall_n
        a.q = self.rowsum.q if self.rowsum is not None else self.no_vec
        a.dm, a.dP, a.dw, a.transport, a.dt_bound = self.dm, self.dP, self.dw, self.transport, self.bound
        a.shift, a.inv_tau = self.shift, T(1.0 / self.tau)
        if self.shifting is not None:
            s = self.shift_args = shifting_args(self.dtype)()
            s.clock, s.U, s.dx, s.rho0 = self.tau_clock, T(self.setup.U_ref), T(self.dx), T(self.setup.rho0)
            s.m, s.rho, s.h, s.surf, s.out = self.m, self.rho, self.h, self.surf, self.shift
        if self.laplacian_moments is not None:
            mo = self.laplacian_moment_args = moment_args(self.dtype, tensor)()
            mo.w, mo.n = self.w, self.lap_n
        wa = self.wall_args = wall_args(self.dtype)()
        wa.nf, wa.phys, wa.v, wa.rho, wa.p, wa.wall_v = self.nf, self.phys, self.v, self.rho, self.p, self.wall_v
        self._correction_args(self.w)
        if self.muscl_gradients is not None:
            r = self.muscl_args = gradient_args(self.dtype)()
            r.w, r.grad_h, r.B, r.q, r.f, r.out = self.w, self.no_vec, self.B, self.no_vec, self.muscl_fields, \
                self.slope

    # ------------------------------------------------------------------------------------ the pipelines

    def _pipelines(self) -> None:
        """The right-hand side (``rhs``: neighbours, EOS, walls, corrections, MUSCL gradients, the shifting transport
        velocity, the Riemann pair fluxes) and the end of a step (``step_end``: the health check), declared once."""
        nf, n, T = self.nf, self.n, self.T
        p = self.rhs = Pipeline(self.grid, self.x, self.h, self.device)
        p.build_grid()
        p.launch("eos", self.eos, nf, [self.phys, self.rho, self.p])
        p.gather("walls", self.wall_state, self.wall_args, (nf, n))
        p.gather("laplacian moment", self.laplacian_moments, getattr(self, "laplacian_moment_args", None), (0, nf))
        p.gather("correction matrix", self.correction, self.correction_args, (0, n))
        if self.grad_h_pass is not None:
            p.gather("grad h", self.grad_h_pass, self.grad_h_args, (0, n))
            p.launch("grad h", self.copy_vec, n, [self.grad_h2.reshape((n,)), self.grad_h])
        p.gather("correction matrix (own h)", self.correction_own_h, getattr(self, "correction_own_h_args", None),
                 (0, n))
        if self.rowsum is not None:
            rs, iterations = self.rowsum, int(self.params["row_sum_iterations"])
            p.call("row-sum correction", lambda: rs.step(self.grad_h, self.B_op, iterations,
                                                                            ROW_SUM_START_TOL[self.dtype]),
                   rs.kernels)
        if self.muscl_gradients is not None:
            p.launch("MUSCL gradients", self.pack_muscl, n, [nf, self.p, self.v, self.wall_v, self.muscl_fields])
            p.gather("MUSCL gradients", self.muscl_gradients, self.muscl_args, (0, nf))
        shift_args = getattr(self, "shift_args", None)
        p.gather("surface indicator", self.surface_indicator, shift_args, (0, nf))
        p.gather("shifting (transport velocity)", self.shifting, shift_args, (0, nf))
        p.gather("riemann fluxes", self.riemann_fluxes, self.flux_args, (0, nf))
        e = self.step_end = Pipeline(self.grid, self.x, self.h, self.device)
        lo, hi = (float(self.params[k]) - 1.0 for k in ("fail_density_below", "fail_density_above"))
        e.launch("health", self.health, nf, [T(self.setup.rho0), T(lo), T(hi), self.dom_lo, self.dom_hi, self.x,
                                             self.v, self.rho, self.clock.clock, self.clock.counter,
                                             *self.failures.arrays], listed=False)
        if self.rowsum is not None:
            rs, clock, failures = self.rowsum, self.clock, self.failures
            e.call("row-sum check", lambda: rs.check(clock, failures, nf), listed=False)

    # ----------------------------------------------------------------------------- the right-hand side

    def rates(self) -> None:
        self.rhs.run()

    def choose_dt(self) -> None:
        self.clock.choose(self.bound)

    def after_update(self) -> None:
        wp.launch(self.derive, dim=self.nf, inputs=[self.phys, self.w, self.m, self.P, self.rho, self.v, self.p],
                  device=self.device)

    def end_of_step(self) -> None:
        self.step_end.run()

    # ------------------------------------------------------------------------------------------ hooks

    phys_holders = ("flux_args", "wall_args")

    def after_restore(self, t: float) -> None:
        super().after_restore(t)  # gravity, the neighbour list and the wall normals of the restored order
        self.after_update()

    def extra_record(self, row: dict) -> None:
        row["volume"] = math.fsum(self.w.numpy()[: self.nf].astype(np.float64))

    def _field_arrays(self) -> dict:
        return {**super()._field_arrays(), "volume": self.w}

    def passes(self) -> list:
        return self.rhs.names() + self.step_end.names()

    def summary(self, res) -> dict:
        pairs = self.fluid_pairs(res)
        return {"cell_sorts": self.cells.sorts, "dim": self.dim, "terms": list(self.terms),
                "case_terms_not_used": self.ignored, "passes": self.passes(), "pairs": pairs,
                "wall_particles": self.nw, "correction_fallbacks": self.fallbacks, "h": self.hval,
                "c0": self.setup.c0, "riemann": self.params["riemann"], "order": self.order,
                "limiter": self.params["limiter"] if self.order == 2 else None,
                "dissipation": self.params["dissipation"], "wall_mirror": self.wall_mirror,
                "pair_gradient": f"{self.spec.name}.flux_pair ({self.spec.pair_gradient})",
                "periodic": list(self.periodic), "neighbour_list": self.grid.list_summary(),
                "box": None if self.setup.box is None else self.setup.box.tolist()}


def build(case, params: dict, ops: dict) -> SPHALESolver:
    return SPHALESolver(case, params, ops)
