# NOTE: no `from __future__ import annotations` here: Warp must evaluate kernel annotations.
"""The solver protocol the integrator objects drive in a differentiable run (:mod:`.adjoint`): a
:class:`State` of rebound arrays and the :class:`Stepper` that offers ``rates``, ``choose_dt``, ``after_update`` and
the state arithmetic over them, so that a window of steps recorded on one tape keeps every intermediate state."""

import warp as wp


class State:
    """The state after a step: positions, velocities and density deviations of the fluid particles, and the rates
    of the last evaluation (position Verlet's half step reads them)."""

    def __init__(self, x, v, rho, dv, drho, bound=None):
        self.x, self.v, self.rho, self.dv, self.drho = x, v, rho, dv, drho
        self.bound = bound  # the last evaluation's dt bound (not differentiated: the next verlet dt)

    @property
    def arrays(self) -> tuple:
        return self.x, self.v, self.rho, self.dv, self.drho


class NoTape:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


class Stepper:
    """The solver protocol an integrator object drives (warp_sph.integrators), over rebound arrays: every update
    writes a new array (recorded on the tape when one is given), nothing is overwritten."""

    def __init__(self, model, st: State, dt, tape):
        self.m, self.tape = model, tape
        self.dt_given = dt
        self.dt = None
        self.cur = {"x": st.x, "v": st.v, "rho": st.rho}
        self.rate = {"v": st.dv, "rho": st.drho}
        self.bound = st.bound
        self.saved = None
        self.sum = None
        self.state_vector = self

    def ctx(self):
        return self.tape if self.tape is not None else NoTape()

    def _rate_of(self, name):
        return self.cur["v"] if name == "x" else self.rate[name]

    def _new(self, name):
        m = self.m
        return wp.zeros(m.nf, dtype=m.T if name == "rho" else m.vec, device=m.device, requires_grad=True)

    def _kernels(self, name):
        return self.m.k_pos if name == "x" else self.m.k_vec if name == "v" else self.m.k_scal

    # ------------------------------------------------------------------ the solver's side

    def rates(self):
        d = self.m.rates(self.cur["x"], self.cur["v"], self.cur["rho"], self.tape)
        self.rate = {"v": d[0], "rho": d[1]}
        self.bound = d[2]

    def choose_dt(self):
        self.dt = self.dt_given if self.dt_given is not None else self.m.choose_dt(self.bound)

    def after_update(self):
        pass

    # -------------------------------------------------------------- the state vector's side

    def save(self, groups=("positions", "fields")):
        self.saved = dict(self.cur)  # (rebinding: every group costs nothing)

    def step_from(self, positions=("saved", 0.0), fields=("saved", 0.0)):
        m, T = self.m, self.m.T
        for name in ("x", "v", "rho"):
            base, c = positions if name == "x" else fields
            src = self.saved[name] if base == "saved" else self.cur[name]
            out = self._new(name)
            with self.ctx():
                wp.launch(self._kernels(name)[0], dim=m.nf, inputs=[T(self.dt), T(c), src, self._rate_of(name), m.lo,
                                                                    m.L, out], device=m.device)
            self.cur[name] = out

    def blend(self, a: float, b: float):
        m, T = self.m, self.m.T
        for name in ("x", "v", "rho"):
            U0 = self.saved[name] if self.saved is not None else self.cur[name]
            out = self._new(name)
            with self.ctx():
                wp.launch(self._kernels(name)[1], dim=m.nf, inputs=[T(self.dt), T(a), T(b), U0, self.cur[name],
                                                                    self._rate_of(name), out], device=m.device)
            self.cur[name] = out

    def begin_sum(self):
        self.sum = dict(self.saved)

    def accumulate(self, c: float):
        m, T = self.m, self.m.T
        for name in ("x", "v", "rho"):
            out = self._new(name)
            with self.ctx():
                wp.launch(self._kernels(name)[2], dim=m.nf, inputs=[T(self.dt), T(c), self._rate_of(name),
                                                                    self.sum[name], out], device=m.device)
            self.sum[name] = out

    def end_sum(self):
        self.cur = dict(self.sum)
