# NOTE: no `from __future__ import annotations` here: Warp must evaluate kernel annotations.
"""The differentiable run of the weakly-compressible scheme: backward-enabled variants of its passes and the step
model that :func:`warp_sph.gradient_of_run` drives (docs/differentiable.md, "Differentiable runs").

The particles move, so the geometry is on the tape at every evaluation: positions, smoothing lengths and volumes
reach every pass, and the correction matrices (and grad h, the density gradient, the Laplacian's moments) are
recomputed on the tape from them. The neighbour grid is rebuilt from each evaluation's positions outside the tape
(one grid per evaluation of a recorded window, kept until its backward pass has run: the backward passes replay
the pairs of the forward ones).

What is built (separate memoised variants; the forward kernels keep ``enable_backward=False``):

* the fused interaction loop, the correction matrices (both forms), the auxiliary gradients (grad h, grad rho),
  the Laplacian's moments and delta+ shifting through ``gather_kernel(..., differentiable=True)``, with nu, alpha,
  c0, delta (and the Tait B = rho0 c0^2 / gamma) read from one array ``par`` so that they get adjoints;
* element-wise kernels that never update an array in place: the EOS, the volumes, and the integrators' state
  arithmetic (``step_from``, ``blend``, ``accumulate``) into new arrays, with the periodic wrap written as one vector
  expression (Warp's adjoint of an in-place component store doubles it).

The integrator objects of :mod:`warp_sph.integrators` drive the step unchanged: :class:`Stepper` offers them the
solver protocol (``rates``, ``choose_dt``, ``after_update``, ``state_vector``) over arrays that are rebound, never
overwritten, so that a window of steps recorded on one tape keeps every intermediate state it needs.

Not differentiated, by construction: the neighbour set (C1 across a change of pairs: the kernels vanish with their
first derivative at the support), dt (given, or chosen by the forward sweep exactly as the solver's device clock
does and replayed: a stop-gradient through a min over particles), and the switches, whose derivative is that of
the branch taken: the fallback of the correction matrix to the identity (the smallest distance of a particle to
it over the run is reported, ``switch_margin``), the approaching-pair test of the artificial viscosity, and the cap
of the shifting displacement at 0.2 dx. Refused, with the reason: walls (the Adami wall state and its clamp are
not built for the tape), a free surface, summation density, variable h, the row-sum corrected operators (a CG
solve per evaluation: its implicit adjoint exists for one evaluation, not yet per step) and a gravity ramp.
"""

import numpy as np
import warp as wp

from warp_sph.plugin import (InputError, NeighbourGrid, correction_ad_args, correction_kernel, gradient_args,
                             gradient_kernel, laplacian_info, moment_args, moment_kernel, operator_info, warp_types)

from ..tank.physics import AUX_GRADIENT
from ..tank.shifting import shifting_args, shifting_kernel
from .adjoint_kernels import elementwise_ad_kernels, state_ad_kernels
from .adjoint_stepper import NoTape, State, Stepper
from .passes import interaction_args, interaction_kernel

#: par = [nu, alpha, c0, delta, tait_B]: the scalar parameters a run is differentiated with respect to (B = rho0
#: c0^2 / gamma as the forward solver forms it on the host, so that the variant's numbers equal the forward's;
#: dL/dc0 collects dL/dB 2 B / c0)
PAR_NU, PAR_ALPHA, PAR_C0, PAR_DELTA, PAR_B = range(5)


class WCSPHAdjoint:
    """The step model of a differentiable wcsph run (periodic fluid without walls or free surface; every
    integrator of the scheme; constant h), built on a set-up WCSPHSolver whose particles, operators and
    constants it reads. The driver (:mod:`warp_sph.adjoint_run`) calls ``inputs``, ``initial``, ``step``,
    ``fields``, ``seed`` and ``input_gradients``."""

    #: what a run can be differentiated with respect to: name -> what it is
    inputs = {"velocity": "initial velocity per fluid particle, (N, d)",
              "density": "initial density per fluid particle (the masses are the case's)",
              "positions": "initial positions per fluid particle, (N, d)",
              "nu": "kinematic viscosity (scalar)",
              "alpha": "Monaghan's artificial-viscosity coefficient (scalar; the term must be on: alpha > 0)",
              "c0": "artificial sound speed (scalar: the Tait B = rho0 c0^2 / gamma, the diffusion term)",
              "delta": "density-diffusion coefficient (scalar; the term must be on)",
              "h_factor": "smoothing length over dx (scalar; h = h_factor dx for every particle)"}
    #: the scalar inputs (given through initial={...} like the fields)
    scalars = ("nu", "alpha", "c0", "delta", "h_factor")
    #: the fields a loss reads (and returns cotangents for)
    loss_fields = ("x", "velocity", "density")

    def __init__(self, solver):
        s = self.s = solver
        self._refuse(s)
        self.T, self.vec, self.mat = warp_types(s.dtype)
        self.np_dtype = np.float64 if s.dtype == "float64" else np.float32
        self.nf, self.n, self.device, self.dim = s.nf, s.n, s.device, s.dim
        self.lo, self.L = s.lo, s.L
        self.field_shapes = {"x": (s.nf, s.dim), "velocity": (s.nf, s.dim), "density": (s.nf,)}
        kname, dim, dtype, periodic, terms = s.kname, s.dim, s.dtype, s.periodic, s.terms
        sd, sp = operator_info(s.operators["divergence"]), operator_info(s.operators["pressure_gradient"])
        visc = laplacian_info(s.operators["viscosity"])
        self.inter = interaction_kernel(sd.name, sp.name, kname, dim, dtype, periodic, terms, visc.name,
                                               differentiable=True)
        self.momk = moment_kernel(visc.name, kname, dim, periodic, dtype, ordered=True, differentiable=True) \
            if s.laplacian_moments is not None else None
        surface = float(s.params["surface_lambda"]) > 0.0
        self.corr = correction_kernel(kname, dim, periodic, dtype, "mean_h", False, True, surface, True) \
            if s.correction is not None else None
        self.corr_op = correction_kernel(kname, dim, periodic, dtype, "own_h", True, True, surface, True) \
            if s.correction_own_h is not None else None
        aux = lambda: gradient_kernel(AUX_GRADIENT, kname, dim, periodic, dtype, 1,  # noqa: E731
                                              differentiable=True, ordered=True)
        self.ghk = aux() if s.grad_h_pass is not None else None
        self.grho = aux() if s.grad_rho_pass is not None else None
        self.shiftk = shifting_kernel(kname, dim, dtype, periodic, False, differentiable=True) \
            if s.shifting is not None else None
        self.k_eos, self.k_volume, self.k_shift = elementwise_ad_kernels(dtype, periodic, s.setup.gamma)
        self.k_pos = state_ad_kernels(dtype, "vec", periodic)
        self.k_vec = state_ad_kernels(dtype, "vec")
        self.k_scal = state_ad_kernels(dtype, "scalar")
        self.needs_volume = any(k is not None for k in (self.corr, self.ghk, self.grho, self.corr_op, self.momk))
        self.switch_margin = float("inf")
        self._pool, self._pool_i, self._pool_tape = [], 0, None
        self._grid0 = None
        self.order = s.cells.order_numpy()

    @staticmethod
    def _refuse(s) -> None:
        """The cases and options a differentiable wcsph run does not cover, each with its reason."""
        terms = s.terms
        why = []
        if s.nw:
            why.append("walls (the Adami wall state is not built for the tape; use a periodic case such as "
                       "taylor_green)")
        if s.setup.free_surface:
            why.append("a free surface (shifting's normal removal and the surface fallback of B are switches at "
                       "every step)")
        if "summation_density" in terms:
            why.append("summation density (use density=continuity)")
        if s.setup.variable_h:
            why.append("variable h (use graded=1)")
        if s.rowsum is not None:
            why.append(f"the row-sum corrected operator {s.row_sum_op!r} (a CG solve at every evaluation; its implicit "
                       f"adjoint exists for one evaluation, warp_sph.Evaluator.vjp, not yet per step; use "
                       f"lacome or a renormalised pair)")
        if "gravity" in terms and s.setup.gravity_ramp > 0:
            why.append("a gravity ramp")
        if getattr(s, "shift_correction", None) is not None:
            why.append("the Taylor correction of shifted fields (shifting_correction=taylor: its gradient pass is not "
                       "built for the tape; use shifting_correction=none)")
        if why:
            raise InputError("a differentiable wcsph run does not cover " + "; ".join(why))

    @property
    def kernels(self) -> list:
        ks = [self.inter, self.momk, self.corr, self.corr_op, self.ghk, self.grho, self.shiftk, self.k_eos,
              self.k_volume, self.k_shift, *self.k_pos, *self.k_vec, *self.k_scal]
        return [k for k in ks if k is not None]

    # ------------------------------------------------------------------------------------------ inputs

    def defaults(self) -> dict:
        """The case's values of the inputs (numpy, the case's order)."""
        s = self.s
        f = s.fields()
        return {"velocity": f["velocity"], "density": f["density"], "positions": f["x"],
                "nu": float(s.setup.nu), "alpha": float(s.setup.alpha), "c0": float(s.setup.c0),
                "delta": float(s.setup.delta), "h_factor": float(s.hf)}

    def check_initial(self, name: str, value):
        """An override of one input as numpy (shape and finiteness checked; InputError naming the fix)."""
        if name in self.scalars:
            try:
                v = float(value)
            except (TypeError, ValueError):
                raise InputError(f"initial[{name!r}] must be a number, got {value!r}") from None
            positive = name in ("c0", "h_factor")
            if not np.isfinite(v) or v < 0 or (positive and v == 0):
                raise InputError(f"initial[{name!r}] must be a finite number {'> 0' if positive else '>= 0'}, "
                                 f"got {value!r}")
            return v
        shape = (self.nf, self.dim) if name in ("velocity", "positions") else (self.nf,)
        a = np.asarray(value, dtype=np.float64)
        if a.shape != shape:
            raise InputError(f"initial[{name!r}] must be shaped {shape}, one value per fluid particle in the case's "
                             f"order; got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise InputError(f"initial[{name!r}] contains non-finite values (first at particle "
                             f"{int(np.argwhere(~np.isfinite(a.reshape(self.nf, -1)))[0][0])})")
        if name == "density" and np.any(a <= 0):
            raise InputError(f"initial['density'] must be > 0 (first at particle {int(np.argmax(a <= 0))})")
        return a

    def _dev(self, a, dtype, requires_grad=True):
        return wp.array(np.ascontiguousarray(a, dtype=self.np_dtype), dtype=dtype, device=self.device,
                        requires_grad=requires_grad)

    def _internal(self, a):
        """Case order -> the solver's slot order (numpy)."""
        return self.s.cells.to_internal(np.asarray(a, dtype=np.float64), self.order)

    def _user(self, a):
        return self.s.cells.to_user(np.asarray(a, dtype=np.float64), self.order)

    def _pad(self, a):
        return np.pad(np.asarray(a, dtype=np.float64), ((0, 0), (0, 3 - self.dim)))

    def initial(self, values: dict, tape) -> State:
        """Input arrays (requires_grad) from numpy, and the first evaluation of the rates recorded on `tape`."""
        s, T = self.s, self.T
        rho0 = float(s.setup.rho0)
        hf = float(values["h_factor"])
        c0 = float(values["c0"])
        B = rho0 * c0**2 / float(s.setup.gamma)  # as WCSPHSolver._set_physics forms it
        self.values = values
        self.inp = {"positions": self._dev(self._pad(self._internal(values["positions"])), self.vec),
                    "velocity": self._dev(self._pad(self._internal(values["velocity"])), self.vec),
                    "density": self._dev(self._internal(np.asarray(values["density"]) - rho0), T),
                    "h": self._dev(np.full(self.n, hf * s.dx), T),
                    "par": self._dev([values["nu"], values["alpha"], c0, values["delta"], B], T)}
        self.hf, self.c0, self.B = hf, c0, B
        self.m = s.m
        self.phys = s.phys
        d = self.rates(self.inp["positions"], self.inp["velocity"], self.inp["density"], tape, first=True)
        return State(self.inp["positions"], self.inp["velocity"], self.inp["density"], d[0], d[1], d[2])

    def input_gradients(self) -> dict:
        g = {k: a.grad.numpy().astype(np.float64) for k, a in self.inp.items()}
        d = self.dim
        par = g["par"]
        return {"positions": self._user(g["positions"][:, :d]), "velocity": self._user(g["velocity"][:, :d]),
                "density": self._user(g["density"]), "nu": float(par[PAR_NU]), "alpha": float(par[PAR_ALPHA]),
                "c0": float(par[PAR_C0] + par[PAR_B] * 2.0 * self.B / self.c0), "delta": float(par[PAR_DELTA]),
                "h_factor": float(g["h"] @ np.full(self.n, self.s.dx))}

    def clone(self, state: State, requires_grad: bool) -> State:
        return State(*(wp.clone(a, requires_grad=requires_grad) for a in state.arrays), bound=state.bound)

    # ------------------------------------------------------------------------------ one evaluation

    def _grid(self, tape, first: bool):
        """A neighbour grid for one evaluation: the forward sweep reuses one; a recorded window takes one per
        evaluation (its backward replays the pairs, so the grid must outlive the recording), reused by the next
        window; the initial evaluation keeps its own (the initial tape's backward runs last)."""
        s = self.s
        support = float(s.grid.context.support)
        make = lambda: NeighbourGrid(s.x, s.dim, support * self.hf * s.dx, support, s.setup.box,  # noqa: E731
                                     s.periodic, s.dtype, s.device, search=s.grid.search)
        if first:
            self._grid0 = self._grid0 or make()
            return self._grid0
        if tape is None:
            if not self._pool:
                self._pool.append(make())
            return self._pool[0]
        if tape is not self._pool_tape:
            self._pool_tape, self._pool_i = tape, 0
        if self._pool_i == len(self._pool):
            self._pool.append(make())
        g = self._pool[self._pool_i]
        self._pool_i += 1
        return g

    def _zeros(self, n, dtype=None, shape=None):
        return wp.zeros(shape or n, dtype=dtype or self.T, device=self.device, requires_grad=True)

    def _correction(self, kernel, grid, x, h, vol, grad_h, rows):
        s, T = self.s, self.T
        a = correction_ad_args(s.dtype)()
        a.w, a.grad_h = vol, grad_h
        a.det_min, a.cond_max, a.lam_min = T(1e-6), T(1e3), T(float(s.params["surface_lambda"]))
        a.B = self._zeros(self.n, self.mat)
        a.flag = wp.zeros(self.n, dtype=wp.int32, device=self.device)
        a.margin = wp.full(self.n, 1e30, dtype=T, device=self.device)
        kernel.launch(grid, x, h, a, (0, rows))
        self.switch_margin = min(self.switch_margin, float(a.margin.numpy()[:rows].min()))
        return a.B

    def _aux_gradient(self, kernel, grid, x, h, vol, B, f, rows):
        """grad f (the AUX_GRADIENT operator) of a scalar field f into an (n,) vec array (a view of (n, 1))."""
        g = gradient_args(self.s.dtype)()
        g.w, g.grad_h, g.B, g.q, g.f = vol, self.s.no_vec, B, self.s.no_vec, f.reshape((self.n, 1))
        g.out = self._zeros(self.n, self.vec, (self.n, 1))
        kernel.launch(grid, x, h, g, (0, rows))
        return g.out.reshape((self.n,))

    def rates(self, x, v, rho, tape, first: bool = False):
        """The scheme's right-hand side (WCSPHSolver.rates, the passes a periodic fluid without walls runs) of the
        state (x, v, rho') into new arrays: (dv, drho, bound)."""
        s, T, n, nf, dev = self.s, self.T, self.n, self.nf, self.device
        h, par = self.inp["h"], self.inp["par"]
        grid = self._grid(tape, first)
        grid.build(x)  # outside the tape: the pairs are fixed
        ctx = tape if tape is not None else NoTape()
        with ctx:
            p = self._zeros(n)
            wp.launch(self.k_eos, dim=nf, inputs=[self.phys, par, rho, p], device=dev)
            vol = s.vol
            if self.needs_volume:
                vol = self._zeros(n)
                wp.launch(self.k_volume, dim=n, inputs=[self.m, rho, T(s.setup.rho0), vol], device=dev)
            lap_n = s.lap_n
            if self.momk is not None:
                mo = moment_args(s.dtype)()
                mo.w, mo.n = vol, self._zeros(n)
                self.momk.launch(grid, x, h, mo, (0, nf))
                lap_n = mo.n
        # (the correction passes read their switch margins on the host: outside the tape's context, harmless)
        with ctx:
            B = self._correction(self.corr, grid, x, h, vol, s.no_vec, s.n_corr) if self.corr is not None else s.B
            grad_h = self._aux_gradient(self.ghk, grid, x, h, vol, B, h, n) if self.ghk is not None else s.grad_h
            B_op = self._correction(self.corr_op, grid, x, h, vol, grad_h, n) if self.corr_op is not None else B
            grad_rho = self._aux_gradient(self.grho, grid, x, h, vol, B, rho, nf) if self.grho is not None \
                else s.grad_rho
            a = interaction_args(s.dtype)()
            a.nf, a.phys, a.v, a.rho, a.m, a.p, a.h = nf, self.phys, v, rho, self.m, p, h
            a.grad_h, a.B, a.wall_v, a.wall_n, a.grad_rho = grad_h, B_op, s.wall_v, s.wall_n, grad_rho
            a.q, a.lap_n, a.par = s.no_vec, lap_n, par
            a.dv, a.drho = self._zeros(n, self.vec), self._zeros(n)
            a.dt_bound = wp.zeros(n, dtype=T, device=dev)
            self.inter.launch(grid, x, h, a, (0, nf))
        return a.dv, a.drho, a.dt_bound

    # -------------------------------------------------------------------------------------------- a step

    def choose_dt(self, bound) -> float:
        """dt as the forward solver's device clock chooses it (its own kernels and clock: t, the last dt and the
        growth limit carry over), read on the host."""
        clock = self.s.clock
        clock.choose(bound)
        return float(clock.clock.numpy()[1])

    def step(self, st: State, dt, t: float, tape) -> tuple:
        """One step from `st` recorded on `tape` (None: not recorded) into new arrays: (state, dt). dt None
        chooses it as the solver does (from the last evaluation's bound for position Verlet)."""
        s = self.s
        run = Stepper(self, st, dt, tape)
        s.integrator.step(run)
        x = run.cur["x"]
        if self.shiftk is not None:  # delta+ shifting after the step (WCSPHSolver.end_of_step)
            grid = self._grid(tape, False)
            grid.build(x)
            sh = shifting_args(s.dtype)()
            sh.clock = wp.array([0.0, run.dt, run.dt], dtype=self.T, device=self.device)
            sh.U, sh.dx, sh.rho0 = s.shift_args.U, s.shift_args.dx, s.shift_args.rho0
            sh.m, sh.rho, sh.h = self.m, run.cur["rho"], self.inp["h"]
            sh.surf = s.surf  # unread (no free surface here), but a struct field the tape must find set
            sh.out = self._zeros(self.n, self.vec)
            xs = self._zeros(self.nf, self.vec)
            with run.ctx():
                self.shiftk.launch(grid, x, self.inp["h"], sh, (0, self.nf))
                wp.launch(self.k_shift, dim=self.nf, inputs=[x, sh.out, self.lo, self.L, xs], device=self.device)
            x = xs
        return State(x, run.cur["v"], run.cur["rho"], run.rate["v"], run.rate["rho"], run.bound), run.dt

    # ---------------------------------------------------------------------------------------- the loss

    def fields(self, st: State) -> dict:
        d, rho0 = self.dim, float(self.s.setup.rho0)
        return {"x": self._user(st.x.numpy()[: self.nf, :d]), "velocity": self._user(st.v.numpy()[: self.nf, :d]),
                "density": rho0 + self._user(st.rho.numpy()[: self.nf])}

    def seed(self, st: State, cotangents: dict) -> None:
        """Add dL/d(fields) of a loss term at this state to the adjoints of its arrays."""
        arrays = {"x": st.x, "velocity": st.v, "density": st.rho}
        for name, c in cotangents.items():
            a = arrays[name]
            c = self._internal(c)
            if c.ndim == 2:
                c = self._pad(c)
            g = a.grad.numpy().astype(np.float64) + c
            a.grad.assign(wp.array(g.astype(self.np_dtype), dtype=a.dtype, device=self.device))
