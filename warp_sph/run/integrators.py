# NOTE: no `from __future__ import annotations` here: Warp must evaluate kernel annotations.
"""Time integrators as objects on top of a solver's right-hand side.

A solver declares its evolving arrays as a :class:`StateVector` — each :class:`StateVar` with the array its
``rates()`` writes the time derivative into, in one of two groups: ``positions`` (advanced with a velocity,
wrapped into a periodic box) and ``fields``. An integrator sees only ``solver.rates()``, ``solver.choose_dt()``,
``solver.after_update()`` and the state vector's device arithmetic, all launched without host synchronisation:

* ``step_from(positions=(base, c), fields=(base, c))``: U <- U_base + c dt L, base "saved" (U0) or "current";
* ``blend(a, b)``: U <- a U0 + b (U + dt L) (the Shu-Osher form of SSP Runge-Kutta stages);
* ``save()`` (U0 <- U), ``begin_sum()`` (A <- U0), ``accumulate(c)`` (A <- A + c dt L), ``end_sum()`` (U <- A).

Within one update the positions go first (their rate may be a field, such as the velocity), so each particle
reads the rates of the same state it would in a fused kernel.
"""

import functools

import warp as wp

from ..base.types import warp_types


def _elem(dtype: str, kind: str):
    T, vec, _ = warp_types(dtype)
    return {"scalar": T, "vec": vec}[kind]


@functools.cache
def wrap_func(dtype: str, periodic: tuple):
    """A Warp function ``wrap(x, lo, L) -> x`` that maps a position back into the periodic box (lower corner
    `lo`, lengths `L`) along the axes `periodic` marks, leaving the others as they are (cached per dtype and
    periodicity)."""
    T, vec, _ = warp_types(dtype)
    per = tuple(periodic) + (False,) * (3 - len(periodic))

    @wp.func
    def wrap(xn: vec, lo: vec, L: vec):
        if wp.static(per[0]):
            xn[0] = lo[0] + wp.mod(wp.mod(xn[0] - lo[0], L[0]) + L[0], L[0])
        if wp.static(per[1]):
            xn[1] = lo[1] + wp.mod(wp.mod(xn[1] - lo[1], L[1]) + L[1], L[1])
        if wp.static(per[2]):
            xn[2] = lo[2] + wp.mod(wp.mod(xn[2] - lo[2], L[2]) + L[2], L[2])
        return xn

    return wrap


@functools.cache
def state_kernels(dtype: str, kind: str, periodic: tuple = ()):
    """(step_from, blend, accumulate, copy) for one element kind ("scalar" or "vec"); vec positions with
    periodic axes are wrapped into the box [lo, lo + L) after step_from."""
    T, vec, _ = warp_types(dtype)
    E = _elem(dtype, kind)
    wraps = kind == "vec" and any(periodic)
    wrap = wrap_func(dtype, tuple(periodic)) if wraps else None

    @wp.kernel(enable_backward=False, module="unique")
    def step_from(clock: wp.array(dtype=T), c: T, base: wp.array(dtype=E), rate: wp.array(dtype=E), lo: vec, L: vec,
                  out: wp.array(dtype=E)):
        i = wp.tid()
        dt = clock[1]
        val = base[i] + (c * dt) * rate[i]
        if wp.static(wraps):
            val = wrap(val, lo, L)
        out[i] = val

    @wp.kernel(enable_backward=False, module="unique")
    def blend(clock: wp.array(dtype=T), a: T, b: T, U0: wp.array(dtype=E), rate: wp.array(dtype=E),
              out: wp.array(dtype=E)):
        i = wp.tid()
        dt = clock[1]
        out[i] = a * U0[i] + b * (out[i] + dt * rate[i])

    @wp.kernel(enable_backward=False, module="unique")
    def accumulate(clock: wp.array(dtype=T), c: T, rate: wp.array(dtype=E), acc: wp.array(dtype=E)):
        i = wp.tid()
        dt = clock[1]
        acc[i] = acc[i] + (c * dt) * rate[i]

    @wp.kernel(enable_backward=False, module="unique")
    def copy(src: wp.array(dtype=E), dst: wp.array(dtype=E)):
        i = wp.tid()
        dst[i] = src[i]

    return step_from, blend, accumulate, copy


class StateVar:
    """One evolving array: its rate array (written by ``rates()``), group, rows advanced and element kind.
    box = (lo, L) and periodic axes wrap positions into the periodic box."""

    def __init__(self, name: str, array, rate, group: str = "fields", rows: int | None = None, kind: str = "scalar",
                 periodic: tuple = (), box=None):
        if group not in ("positions", "fields"):
            raise ValueError(f"StateVar {name!r}: group must be 'positions' or 'fields'")
        self.name, self.array, self.rate, self.group, self.kind = name, array, rate, group, kind
        self.rows = array.shape[0] if rows is None else int(rows)
        self.periodic = tuple(periodic)
        self.box = box
        self.saved = None
        self.sum = None


class StateVector:
    """The device arithmetic integrators need, over a solver's evolving arrays (see the module docstring)."""

    def __init__(self, dtype: str, device: str, clock, variables: list):
        self.dtype, self.device, self.clock = dtype, device, clock
        self.T, self.vec, _ = warp_types(dtype)
        order = {"positions": 0, "fields": 1}
        self.vars = sorted(variables, key=lambda v: order[v.group])  # positions first (stable)
        for v in self.vars:
            v.kernels = state_kernels(dtype, v.kind, v.periodic if v.group == "positions" else ())
            lo, L = v.box if v.box is not None else (self.vec(), self.vec(1.0, 1.0, 1.0))
            v.lo, v.L = lo, L

    def kernels(self) -> list:
        """Every Warp kernel the state arithmetic launches (to compile them before a run)."""
        return [k for v in self.vars for k in v.kernels]

    def _launch(self, k, v, inputs) -> None:
        wp.launch(k, dim=v.rows, inputs=inputs, device=self.device)

    def save(self, groups=("positions", "fields")) -> None:
        """U0 <- U (for the variables of the given groups)."""
        for v in self.vars:
            if v.group not in groups:
                continue
            if v.saved is None:
                v.saved = wp.zeros_like(v.array)
            self._launch(v.kernels[3], v, [v.array, v.saved])

    def step_from(self, positions=("saved", 0.0), fields=("saved", 0.0)) -> None:
        """U <- U_base + c dt L per group, (base, c) with base "saved" or "current"; positions first. ("current", 0)
        leaves a variable as it is and launches nothing, but for periodic positions (it wraps them)."""
        for v in self.vars:
            base, c = positions if v.group == "positions" else fields
            if base == "current" and c == 0.0 and not (v.group == "positions" and any(v.periodic)):
                continue
            src = v.saved if base == "saved" else v.array
            self._launch(v.kernels[0], v, [self.clock.clock, self.T(c), src, v.rate, v.lo, v.L, v.array])

    def blend(self, a: float, b: float) -> None:
        """U <- a U0 + b (U + dt L) for every variable (U0 unused where a = 0 and nothing was saved)."""
        for v in self.vars:
            if v.saved is None:
                v.saved = wp.zeros_like(v.array)
            self._launch(v.kernels[1], v, [self.clock.clock, self.T(a), self.T(b), v.saved, v.rate, v.array])

    def begin_sum(self) -> None:
        """A <- U0."""
        for v in self.vars:
            if v.sum is None:
                v.sum = wp.zeros_like(v.array)
            self._launch(v.kernels[3], v, [v.saved, v.sum])

    def accumulate(self, c: float) -> None:
        """A <- A + c dt L."""
        for v in self.vars:
            self._launch(v.kernels[2], v, [self.clock.clock, self.T(c), v.rate, v.sum])

    def end_sum(self) -> None:
        """U <- A."""
        for v in self.vars:
            self._launch(v.kernels[3], v, [v.sum, v.array])


class Integrator:
    """An explicit time integrator: ``step(solver)`` advances one step using only the solver's right-hand side,
    its dt choice and its state vector. ``evaluations``: right-hand-side evaluations per step."""

    name = ""
    evaluations = 0
    summary = ""

    def step(self, s) -> None:
        raise NotImplementedError


class PositionVerlet(Integrator):
    """Symplectic position Verlet (the DualSPHysics form), one evaluation per step: a half step with the last
    rates, one evaluation at the half step, then u^{n+1} = u^n + dt a_1/2 and x^{n+1} = x_1/2 + dt/2 u^{n+1}."""

    name, evaluations = "verlet", 1

    def step(self, s) -> None:
        U = s.state_vector
        s.choose_dt()  # from the rates of the last evaluation
        U.save(groups=("fields",))  # the positions never restart from U0 (the first half step is from U^n itself)
        U.step_from(positions=("current", 0.5), fields=("current", 0.5))
        s.after_update()
        s.rates()
        U.step_from(positions=("current", 0.0), fields=("saved", 1.0))
        U.step_from(positions=("current", 0.5), fields=("current", 0.0))
        s.after_update()


class PredictorCorrector(Integrator):
    """Midpoint predictor-corrector: U_1/2 = U^n + dt/2 L(U^n), U^{n+1} = U^n + dt L(U_1/2)."""

    name, evaluations = "predictor_corrector", 2

    def step(self, s) -> None:
        U = s.state_vector
        s.rates()
        s.choose_dt()
        U.save()
        U.step_from(positions=("saved", 0.5), fields=("saved", 0.5))
        s.after_update()
        s.rates()
        U.step_from(positions=("saved", 1.0), fields=("saved", 1.0))
        s.after_update()


class RK4(Integrator):
    """The classical four-stage Runge-Kutta method."""

    name, evaluations = "rk4", 4

    def step(self, s) -> None:
        U = s.state_vector
        s.rates()
        s.choose_dt()
        U.save()
        U.begin_sum()
        for c_stage, c_acc in ((0.5, 1.0 / 6.0), (0.5, 1.0 / 3.0), (1.0, 1.0 / 3.0), (None, 1.0 / 6.0)):
            U.accumulate(c_acc)
            if c_stage is None:
                break
            U.step_from(positions=("saved", c_stage), fields=("saved", c_stage))
            s.after_update()
            s.rates()
        U.end_sum()
        U.step_from(positions=("current", 0.0), fields=("current", 0.0))  # wraps periodic positions
        s.after_update()


class ForwardEuler(Integrator):
    """U^{n+1} = U^n + dt L(U^n)."""

    name, evaluations = "euler", 1

    def step(self, s) -> None:
        U = s.state_vector
        s.rates()
        s.choose_dt()
        U.blend(0.0, 1.0)
        s.after_update()


class SSPRK2(Integrator):
    """Strong-stability-preserving RK2 (Heun, Shu-Osher form): U_1 = U^n + dt L(U^n),
    U^{n+1} = U^n / 2 + (U_1 + dt L(U_1)) / 2."""

    name, evaluations = "ssp_rk2", 2

    def step(self, s) -> None:
        U = s.state_vector
        U.save()
        s.rates()
        s.choose_dt()
        U.blend(0.0, 1.0)
        s.after_update()
        s.rates()
        U.blend(0.5, 0.5)
        s.after_update()


INTEGRATORS = {cls.name: cls for cls in (PositionVerlet, PredictorCorrector, RK4, ForwardEuler, SSPRK2)}
