# NOTE: no `from __future__ import annotations` here: Warp must evaluate kernel annotations.
"""The differentiable run of the shallow-water scheme: backward-enabled variants of its passes and the step model
that :func:`warp_sph.adjoint_run.gradient_of_run` drives (docs/differentiable.md, "Differentiable runs").

The forward kernels of :mod:`.passes` are built as they are (``enable_backward=False``); the differentiable
variants are separate memoised builds in modules of their own, compiled only when a differentiable run asks:

* the pair-flux pass: ``passes.flux_kernel(..., differentiable=True)``, the forward pass's own pair arithmetic
  (written once; the same numbers bit for bit) built through ``gather_kernel(..., differentiable=True)`` with g
  read from a one-element array (Warp returns no adjoint for a struct's scalar) and nothing of moving particles;
* element-wise kernels that never update an array in place (a tape needs every input of every launch kept):
  ``fill`` (the fluid primitives and their mirror ghosts into new arrays, the derive and ghost kernels in one),
  ``stage`` (U <- a U0 + b (U + dt L), then h = wh / w, q = wq / w or 0 where dry: the integrator's blend and the
  derive kernel in one, into new arrays), ``bed_fill`` (Z of the ghosts from their mothers), ``conserved``
  (w h, w q from the initial depth and discharge), and at order 2 ``pack_Hq`` / ``pack_slope`` (the ghost slopes
  mirrored in the same launch).

A step allocates its own arrays (per-substep state copies), so a window of k steps recorded on one tape keeps all
of them: memory O(N_particles k) for the window, the driver's checkpoints O(N_particles steps / k).

What is fixed (not differentiated): the particles, their weights, smoothing lengths and neighbours; the geometry
the flux operator reads (correction matrices, grad h, the row-sum correction of lacome_consistent), all functions
of the positions only; dt (replayed from the forward run). What is piecewise (derivative of the branch taken):
the dry switch q = 0 where h <= h_dry, the outflow ghost's sub/supercritical switch, the Rusanov/HLL wave-speed
maxima, minmod (order 2), and the positivity clamps of the hydrostatic form.
"""

import functools

import numpy as np
import warp as wp

from warp_sph.plugin import InputError, gradient_args, gradient_kernel, operator_info, warp_types

from .passes import GHOST_WALL, flux_ad_args, flux_kernel, ghost_state_func, pack_kernels


@functools.cache
def elementwise_ad_kernels(dtype: str):
    """(conserved, bed_fill, fill, stage, pack_Hq, pack_slope, pack_Hu), backward-enabled, no array updated in
    place."""
    T, vec, mat = warp_types(dtype)
    ghost_state = ghost_state_func(dtype)

    @wp.kernel(enable_backward=True, module="unique")
    def conserved(w: wp.array(dtype=T), h: wp.array(dtype=T), q: wp.array(dtype=T), wh: wp.array(dtype=T),
                  wq: wp.array(dtype=T)):
        i = wp.tid()
        wh[i] = w[i] * h[i]
        wq[i] = w[i] * q[i]

    @wp.kernel(enable_backward=True, module="unique")
    def bed_fill(nf: int, mother: wp.array(dtype=wp.int32), Z: wp.array(dtype=T), out: wp.array(dtype=T)):
        i = wp.tid()
        m = i
        if i >= nf:
            m = mother[i - nf]
        out[i] = Z[m]

    @wp.kernel(enable_backward=True, module="unique")
    def fill(nf: int, mother: wp.array(dtype=wp.int32), kind: wp.array(dtype=wp.int32), value: wp.array(dtype=T),
             h: wp.array(dtype=T), q: wp.array(dtype=T), grav: wp.array(dtype=T), depth: wp.array(dtype=T),
             discharge: wp.array(dtype=T)):
        # fluid rows copy the state's primitives; ghost rows mirror their mother's (passes.elementwise_kernels'
        # ghosts kernel: wall q -> -q, inflow q = value, outflow h = value while subcritical)
        i = wp.tid()
        if i < nf:
            depth[i] = h[i]
            discharge[i] = q[i]
        else:
            g = i - nf
            m = mother[g]
            hk, qk = ghost_state(kind[g], h[m], q[m], value[g], grav[0])
            depth[i] = hk
            discharge[i] = qk

    @wp.kernel(enable_backward=True, module="unique")
    def stage(dt: T, a: T, b: T, wh0: wp.array(dtype=T), wq0: wp.array(dtype=T), wh: wp.array(dtype=T),
              wq: wp.array(dtype=T), d_wh: wp.array(dtype=T), d_wq: wp.array(dtype=T), w: wp.array(dtype=T),
              h_dry: T, wh_out: wp.array(dtype=T), wq_out: wp.array(dtype=T), h_out: wp.array(dtype=T),
              q_out: wp.array(dtype=T)):
        # the integrators' blend U <- a U0 + b (U + dt L) (the same expression), then derive's h, q
        i = wp.tid()
        mh = a * wh0[i] + b * (wh[i] + dt * d_wh[i])
        mq = a * wq0[i] + b * (wq[i] + dt * d_wq[i])
        wh_out[i] = mh
        wq_out[i] = mq
        hn = mh / w[i]
        qn = mq / w[i]
        if hn <= h_dry:
            qn = T(0.0)
        h_out[i] = hn
        q_out[i] = qn

    pack_Hq, pack_Hu = pack_kernels(dtype, True)

    @wp.kernel(enable_backward=True, module="unique")
    def pack_slope(nf: int, mother: wp.array(dtype=wp.int32), kind: wp.array(dtype=wp.int32),
                   s2: wp.array2d(dtype=vec), out: wp.array(dtype=vec)):
        # fluid rows: (dH/dx, dq/dx); ghost rows: the mother's, mirrored (passes' ghost_slopes)
        i = wp.tid()
        if i < nf:
            out[i] = vec(s2[i, 0][0], s2[i, 1][0], T(0.0))
        else:
            g = i - nf
            m = mother[g]
            o = vec()
            if kind[g] == GHOST_WALL:
                o = vec(-s2[m, 0][0], s2[m, 1][0], T(0.0))
            out[i] = o

    return conserved, bed_fill, fill, stage, pack_Hq, pack_slope, pack_Hu


class State:
    """The state after a step: conserved w h, w q and the derived h, q of the fluid particles (device arrays)."""

    names = ("wh", "wq", "depth", "discharge")

    def __init__(self, wh, wq, depth, discharge):
        self.wh, self.wq, self.depth, self.discharge = wh, wq, depth, discharge

    @property
    def arrays(self) -> tuple:
        return self.wh, self.wq, self.depth, self.discharge


class ShallowWaterAdjoint:
    """The step model of a differentiable shallow-water run (fixed particles; order 1 forward Euler, order 2
    MUSCL + SSP-RK2), built on a set-up ShallowWaterSolver whose geometry it reads. The driver
    (:mod:`warp_sph.adjoint_run`) calls ``inputs``, ``initial``, ``step`` and ``fields``."""

    #: what a run can be differentiated with respect to: name -> what it is
    inputs = {"depth": "initial depth per particle (h at t = 0)",
              "discharge": "initial discharge per particle (q = h u at t = 0)",
              "bed": "bed elevation Z per particle (the initial depth held fixed)",
              "g": "gravity (scalar)"}
    #: the fields a loss reads (and returns cotangents for)
    loss_fields = ("depth", "discharge")
    #: scalar inputs given as keyword parameters of the run (g=...), not through initial={...}
    keyword_scalars = ("g",)
    #: inputs reported with the final state (RunGradient.fields)
    final_inputs = ("bed",)

    def __init__(self, solver):
        if solver.lagrangian:
            raise InputError("differentiable runs of the shallow-water scheme are for fixed particles; the "
                             "geometry of moving ones (neighbours, B, grad h, the row-sum correction) is not on the "
                             "tape; use lagrangian=False")
        self.s = s = solver
        self.T, self.vec, _ = warp_types(s.dtype)
        self.np_dtype = np.float64 if s.dtype == "float64" else np.float32
        self.nf, self.n, self.device = s.nf, s.n, s.device
        self.order = s.order
        p = s.params
        self.fluxk = flux_kernel(s.spec.name, s.kname, s.dtype, s.setup.periodic, s.form, p["flux_function"],
                                 s.order, False, s.limiter, s.variable, differentiable=True)
        (self.k_conserved, self.k_bed, self.k_fill, self.k_stage, k_pack_Hq, self.k_pack_slope,
         k_pack_Hu) = elementwise_ad_kernels(s.dtype)
        self.variable = s.variable
        self.k_pack_Hq = k_pack_Hu if s.variable == "velocity" else k_pack_Hq
        rec = operator_info(s.operators["reconstruction"])
        self.reck = gradient_kernel(rec.name, s.kname, 1, (s.setup.periodic,), s.dtype, 2, True,
                                            differentiable=True) if s.order == 2 else None
        self.stages = ((0.0, 1.0),) if s.order == 1 else ((0.0, 1.0), (0.5, 0.5))  # (a, b) of each blend
        self.cfl, self.dt_max, self.t_end = s.cfl, float(p["dt_max"]), float(p["t_end"])
        self.h_dry = self.T(s.h_dry)
        self.q_in = s.rowsum.q if s.rowsum is not None else s.no_vec

    @property
    def kernels(self) -> list:
        ks = [self.fluxk, self.k_conserved, self.k_bed, self.k_fill, self.k_stage]
        return ks + ([self.k_pack_Hq, self.k_pack_slope, self.reck] if self.order == 2 else [])

    # ------------------------------------------------------------------------------------------ inputs

    def defaults(self) -> dict:
        """The case's values of the inputs (numpy, setup order)."""
        st = self.s.setup
        return {"depth": st.h.copy(), "discharge": st.q.copy(), "bed": st.Z.copy(), "g": float(self.s.g)}

    def check_initial(self, name: str, value):
        """An override of one input as numpy (shape and finiteness checked; InputError naming the fix)."""
        if name == "g":
            v = float(value)
            if not (np.isfinite(v) and v > 0):
                raise InputError(f"initial['g'] must be a finite number > 0, got {value!r}")
            return v
        a = np.asarray(value, dtype=np.float64)
        if a.shape != (self.nf,):
            raise InputError(f"initial[{name!r}] must be shaped ({self.nf},), one value per fluid particle in the "
                             f"case's order; got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise InputError(f"initial[{name!r}] contains non-finite values (first at particle "
                             f"{int(np.argmax(~np.isfinite(a)))})")
        if name == "depth" and np.any(a < 0):
            raise InputError(f"initial['depth'] must be >= 0 (first negative at particle {int(np.argmax(a < 0))})")
        return a

    def initial(self, values: dict, tape) -> State:
        """Input arrays (requires_grad) from numpy, and what is derived of them recorded on `tape`: w h, w q and
        the ghosts' bed. Returns the state at t = 0 (its depth and discharge are the input arrays themselves)."""
        s, T, nf, dev = self.s, self.T, self.nf, self.device
        arr = lambda a: wp.array(np.asarray(a, dtype=self.np_dtype), dtype=T, device=dev, requires_grad=True)  # noqa
        self.inp = {"depth": arr(values["depth"]), "discharge": arr(values["discharge"]), "bed": arr(values["bed"]),
                    "g": arr([values["g"]])}
        self.Z = wp.zeros(self.n, dtype=T, device=dev, requires_grad=True)
        wh = wp.zeros(nf, dtype=T, device=dev, requires_grad=True)
        wq = wp.zeros(nf, dtype=T, device=dev, requires_grad=True)
        with tape:
            wp.launch(self.k_bed, dim=self.n, inputs=[nf, s.mother, self.inp["bed"], self.Z], device=dev)
            wp.launch(self.k_conserved, dim=nf, inputs=[s.w, self.inp["depth"], self.inp["discharge"], wh, wq],
                      device=dev)
        return State(wh, wq, self.inp["depth"], self.inp["discharge"])

    def input_gradients(self) -> dict:
        return {k: (a.grad.numpy().astype(np.float64) if k != "g" else float(a.grad.numpy()[0]))
                for k, a in self.inp.items()}

    def clone(self, state: State, requires_grad: bool) -> State:
        return State(*(wp.clone(a, requires_grad=requires_grad) for a in state.arrays))

    # -------------------------------------------------------------------------------------------- a step

    def _zeros(self, n, dtype=None):
        return wp.zeros(n, dtype=dtype or self.T, device=self.device, requires_grad=True)

    def _rates(self, st: State):
        """One right-hand side of the state into new arrays: (d_wh, d_wq, radius)."""
        s, n, nf, dev = self.s, self.n, self.nf, self.device
        depth, discharge = self._zeros(n), self._zeros(n)
        wp.launch(self.k_fill, dim=n, inputs=[nf, s.mother, s.kind, s.value, st.depth, st.discharge, self.inp["g"],
                                              depth, discharge], device=dev)
        slope = s.no_vec
        if self.order == 2:
            Hq = wp.zeros((n, 2), dtype=self.T, device=dev, requires_grad=True)
            pack = [depth, discharge, self.Z] + ([self.h_dry] if self.variable == "velocity" else [])
            wp.launch(self.k_pack_Hq, dim=n, inputs=pack + [Hq], device=dev)
            r = gradient_args(s.dtype)()
            r.w, r.grad_h, r.B, r.q, r.f = s.w, s.no_vec, s.B, s.no_vec, Hq
            r.out = wp.zeros((n, 2), dtype=self.vec, device=dev, requires_grad=True)
            self.reck.launch(s.grid, s.x, s.h, r)
            slope = self._zeros(n, self.vec)
            wp.launch(self.k_pack_slope, dim=n, inputs=[nf, s.mother, s.kind, r.out, slope], device=dev)
        a = flux_ad_args(s.dtype)()
        a.w, a.grad_h, a.B, a.q, a.Z = s.w, s.grad_h, s.B_op, self.q_in, self.Z
        a.depth, a.discharge, a.slope, a.g, a.h_dry = depth, discharge, slope, self.inp["g"], self.h_dry
        a.d_wh, a.d_wq = self._zeros(nf), self._zeros(nf)
        a.radius = wp.zeros(nf, dtype=self.T, device=dev)
        self.fluxk.launch(s.grid, s.x, s.h, a, (0, nf))
        return a.d_wh, a.d_wq, a.radius

    def choose_dt(self, radius, t: float) -> float:
        """The forward run's dt: cfl / max_i radius_i (at most dt_max), clipped at t_end (DeviceClock, "max"),
        in the run's precision."""
        T = self.np_dtype
        m = T(radius.numpy().max())
        dt = T(self.dt_max)
        if m > 0:
            dt = min(T(self.cfl) / m, T(self.dt_max))
        rem = T(self.t_end) - T(t)
        if dt >= rem:
            dt = max(rem, T(0.0))
        return float(dt)

    def step(self, st: State, dt, t: float, tape) -> tuple:
        """One step from `st` recorded on `tape` (None: not recorded) into new arrays: (state, dt). dt None
        chooses it from the first right-hand side (host read), as the forward solver does."""
        s, nf, dev = self.s, self.nf, self.device
        ctx = tape if tape is not None else _NoTape()
        cur = st
        with ctx:
            for k, (a, b) in enumerate(self.stages):
                d_wh, d_wq, radius = self._rates(cur)
                if dt is None:
                    dt = self.choose_dt(radius, t)
                new = State(self._zeros(nf), self._zeros(nf), self._zeros(nf), self._zeros(nf))
                wp.launch(self.k_stage, dim=nf, inputs=[self.T(dt), self.T(a), self.T(b), st.wh, st.wq, cur.wh,
                                                        cur.wq, d_wh, d_wq, s.w, self.h_dry, *new.arrays],
                          device=dev)
                cur = new
        return cur, dt

    def fields(self, st: State) -> dict:
        return {"depth": st.depth.numpy().astype(np.float64), "discharge": st.discharge.numpy().astype(np.float64)}

    def seed(self, st: State, cotangents: dict) -> None:
        """Add dL/d(fields) of a loss term at this state to the adjoints of its arrays."""
        for name, c in cotangents.items():
            a = getattr(st, name)
            g = a.grad.numpy().astype(np.float64) + c
            a.grad.assign(wp.array(g.astype(self.np_dtype), dtype=self.T, device=self.device))


class _NoTape:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False
