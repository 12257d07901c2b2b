"""Differentiable runs: d(loss of a run)/d(initial fields, bed, scalar parameters) by checkpointed recomputation.

    import warp_sph
    r = warp_sph.gradient_of_run("bump_subcritical", loss, wrt=("depth", "bed", "g"), steps=40, checkpoint_every=5,
                           dx=0.25, initial={"discharge": np.full(100, 4.42)})
    r.value, r.gradients["depth"], r.gradients["bed"], r.gradients["g"], r.fields["depth"], r.dt
    r = warp_sph.gradient_of_run("taylor_green", loss, wrt=("nu", "velocity"), steps=100, dt=8e-4, dx=1/32,
                           initial={"nu": 0.02})              # wcsph: moving particles
    r.gradients["nu"], r.gradients["velocity"]                 # float, (N, 2)

``loss(fields, step) -> (value, {field: dL/dfield})`` is numpy in, numpy out: it is called with the fields of the
state after `step` steps (shallow water: ``fields["depth"]``, ``fields["discharge"]``, one value per fluid particle
in the case's order, and ``fields["x"]`` the fixed positions; wcsph: ``fields["x"]``, ``fields["velocity"]`` (N, d)
and ``fields["density"]`` (N,), all three differentiable) at each step of ``loss_at`` (default: the final step
only; ``"all"``: every step, 0 included), and returns its value and its derivative with respect to the fields it
reads (keys it does not return have zero derivative). The run's loss is the sum of these terms; gauge data (depth
time series at a few particles) is a loss with a term at each observed step.

How: the scheme's solver is set up as for ``simulate`` (same parameters, same operators, same geometry) and offers
a step model (``solver.adjoint_model()``: backward-enabled variants of its passes, per-substep arrays). The forward
sweep runs ``steps`` steps without a tape, keeping the state every ``checkpoint_every`` = k steps; the backward
sweep, from the last window to the first, re-records the k steps of a window on a ``wp.Tape`` from its checkpoint,
seeds the adjoint of its end state (the next window's result plus the loss terms inside the window),
back-propagates, and frees the window. Memory: O(N_particles (steps / k + k)) — steps / k checkpoints of the state
and one window of k steps with their adjoints; work: one forward sweep plus one recorded forward and one backward
per step. dt: given (``dt=``, fixed), or chosen by the forward sweep as the solver would (cfl / max spectral radius,
at most dt_max, clipped at t_end) and replayed unchanged in the backward sweep: the gradient holds dt fixed (a
stop-gradient through the adaptive choice, which is a max over particles).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import warp as wp

from ..base.errors import InputError
from ..ops.adjoint import tape_nbytes
from ..ops.moment_kernels import refuse_undifferentiable
from .simulate import build_solver, resolve_run
from .specs import get_case, get_scheme


@dataclass
class RunGradient:
    """What :func:`gradient_of_run` returns.

    value: the loss (sum of its terms); gradients: input name -> dL/d(input) (numpy per particle in the case's
    order, a float for a scalar), for the names of ``wrt``; fields: the final state (numpy, case order, with x and
    the bed used); dt: the steps' dt (replayed in the backward sweep); time: the final time; steps, checkpoint_every;
    loss_steps: the steps that had a loss term; seconds: {"setup", "forward", "backward"} (the backward sweep
    includes its recomputation); memory: {"checkpoint_bytes", "window_bytes" (the largest window: arrays its tape
    holds and their adjoints), "state_bytes" (one state), "bound"}; switch_margin: the smallest relative distance of
    any particle to the fallback switch of a correction matrix over the run (schemes whose geometry is on the tape:
    the gradient is that of the branch taken, and is not one across a switch; inf where none is recomputed)."""

    value: float
    gradients: dict
    fields: dict
    dt: np.ndarray
    time: float
    steps: int
    checkpoint_every: int
    loss_steps: tuple
    seconds: dict = field(default_factory=dict)
    memory: dict = field(default_factory=dict)
    switch_margin: float = float("inf")


def _tape_bytes(tape) -> int:
    """Bytes of the distinct arrays a tape's launches read and write, and of their adjoints."""
    return sum(tape_nbytes([tape]))


def _steps_of(loss_at, steps: int) -> tuple:
    if loss_at is None:
        return (steps,)
    if isinstance(loss_at, str):
        if loss_at != "all":
            raise InputError(f"loss_at must be None (the final step), 'all' or a list of steps in [0, {steps}]; "
                             f"got {loss_at!r}")
        return tuple(range(steps + 1))
    try:
        out = sorted({int(m) for m in loss_at})
    except (TypeError, ValueError):
        raise InputError(f"loss_at must be None, 'all' or a list of steps in [0, {steps}]; got {loss_at!r}") from None
    bad = [m for m in out if not 0 <= m <= steps]
    if bad or not out:
        raise InputError(f"loss_at must list steps in [0, {steps}] (0: the initial state, {steps}: the final one); "
                         f"got {bad or 'none'}")
    return tuple(out)


def _call_loss(loss, model, fields: dict, step: int, nf: int):
    out = loss(fields, step)
    try:
        value, cot = out
        value = float(value)
        cot = dict(cot)
    except (TypeError, ValueError):
        raise InputError(f"the loss must return (value, {{field: dL/dfield}}) with fields among {model.loss_fields}; "
                         f"at step {step} it returned {type(out).__name__}") from None
    if not math.isfinite(value):
        raise InputError(f"the loss is not finite at step {step} ({value}); check the run (res.fields) and the loss")
    clean = {}
    for k, c in cot.items():
        if k not in model.loss_fields:
            raise InputError(f"the loss returned a derivative for {k!r}; a loss of this scheme reads "
                             f"{', '.join(model.loss_fields)}" + ("" if "x" in model.loss_fields else
                                                                 " (the particles are fixed: x is not differentiated)"))
        c = np.asarray(c, dtype=np.float64)
        shape = getattr(model, "field_shapes", {}).get(k, (nf,))
        if c.shape != shape or not np.all(np.isfinite(c)):
            raise InputError(f"the loss's dL/d{k} at step {step} must be a finite array shaped {shape}; "
                             f"got shape {c.shape}")
        clean[k] = c
    return value, clean


def _checked_steps(loss, steps, checkpoint_every, dt) -> tuple[int, int]:
    """(steps, checkpoint_every) once the arguments of a differentiable run are checked."""
    if not callable(loss):
        raise InputError("loss must be a function loss(fields, step) -> (value, {field: dL/dfield})")
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
        raise InputError(f"steps must be an integer >= 1, got {steps!r}")
    steps = int(steps)
    k = checkpoint_every if checkpoint_every is not None else max(1, int(round(math.sqrt(steps))))
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 1 <= k <= steps:
        raise InputError(f"checkpoint_every must be an integer in [1, steps = {steps}] (default round(sqrt(steps))); "
                         f"got {checkpoint_every!r}")
    if dt is not None and not (isinstance(dt, (int, float, np.floating)) and math.isfinite(dt) and dt > 0):
        raise InputError(f"dt must be None (chosen by the forward run, replayed in the backward one) or a finite "
                         f"number > 0; got {dt!r}")
    return steps, int(k)


def _step_model(case, scheme, operators, params, wrt, initial):
    """The solver of the run, its step model, the inputs to differentiate and their initial values."""
    sspec = get_scheme(scheme or get_case(case).scheme)
    if "neighbour_skin" in sspec.params and "neighbour_skin" not in params:
        params = dict(params, neighbour_skin=0.0)  # the differentiable passes walk the grid: no list to fill
    refuse_undifferentiable(*resolve_run(case, scheme, operators, dict(params))[3].values())  # before anything is built
    solver = build_solver(case, scheme, operators, **params)
    make = getattr(solver, "adjoint_model", None)
    if make is None:
        raise InputError(f"scheme {solver.scheme_name!r} has no differentiable run (its solver offers no "
                         f"adjoint_model()); differentiable runs exist for: shallow_water, wcsph")
    model = make()
    wrt = tuple(model.inputs) if wrt is None else (wrt,) if isinstance(wrt, str) else tuple(wrt)
    unknown = [w for w in wrt if w not in model.inputs]
    if unknown:
        raise InputError(f"cannot differentiate with respect to {unknown}: a run of {solver.scheme_name!r} has "
                         + "; ".join(f"{n!r} ({d})" for n, d in model.inputs.items()))
    values = model.defaults()
    keyword = getattr(model, "keyword_scalars", ())
    for name, v in (initial or {}).items():
        if name not in values or name in keyword:
            raise InputError(f"initial[{name!r}]: give one of {[n for n in values if n not in keyword]} (numpy, one "
                             f"value per fluid particle, or a number for a scalar)"
                             + (f"; {', '.join(keyword)} are keyword parameters ({keyword[0]}=...)" if keyword else ""))
        values[name] = model.check_initial(name, v)
    return solver, model, wrt, values


class _Fields:
    """The fields a loss reads of a state (fixed particles: their positions, read once from the solver)."""

    def __init__(self, solver, model):
        self.solver, self.model, self.x_fixed = solver, model, None

    def __call__(self, st) -> dict:
        f = self.model.fields(st)
        if "x" not in f:
            if self.x_fixed is None:
                self.x_fixed = self.solver.fields()["x"]
            f["x"] = self.x_fixed
        return f


def _forward(model, loss, fields_of, st0, steps, k, dt, loss_steps):
    """The forward sweep without a tape: (last state, loss value, checkpoints every k steps, dts, times)."""
    nf, T = model.nf, model.np_dtype
    value = 0.0
    if 0 in loss_steps:
        value += _call_loss(loss, model, fields_of(st0), 0, nf)[0]
    checkpoints = {0: model.clone(st0, False)}
    dts, times = [], [T(0.0)]
    st = st0
    for m in range(1, steps + 1):
        st, dtm = model.step(st, dt, float(times[-1]), None)
        dts.append(dtm)
        times.append(T(times[-1]) + T(dtm))
        if m in loss_steps:
            value += _call_loss(loss, model, fields_of(st), m, nf)[0]
        if m % k == 0 and m < steps:
            checkpoints[m] = model.clone(st, False)
    return st, value, checkpoints, dts, times


def _backward(model, loss, fields_of, st0, init_tape, checkpoints, dts, times, steps, k, loss_steps) -> int:
    """The backward sweep, window by window from the last: each re-recorded on a tape from its checkpoint, seeded
    with the next window's adjoint and the loss terms inside it. Returns the largest window's tape bytes."""
    nf = model.nf
    carry, window_bytes = None, 0
    for w0 in sorted(checkpoints, reverse=True):
        w1 = min(w0 + k, steps)
        start = model.clone(checkpoints[w0], True)
        tape = wp.Tape()
        cur, seen = start, {}
        for m in range(w0 + 1, w1 + 1):
            cur, _ = model.step(cur, dts[m - 1], float(times[m - 1]), tape)
            if m in loss_steps:
                seen[m] = cur
        if carry is not None:
            for a, c in zip(cur.arrays, carry):
                a.grad.assign(c)
        for m, sm in seen.items():
            model.seed(sm, _call_loss(loss, model, fields_of(sm), m, nf)[1])
        tape.backward()
        window_bytes = max(window_bytes, _tape_bytes(tape))
        carry = [wp.clone(a.grad) for a in start.arrays]
        tape.launches = []  # freed (not tape.reset(): that would zero the shared inputs' adjoints too)
        del tape, cur, seen, start
    for a, c in zip(st0.arrays, carry):  # depth and discharge of st0 are the input arrays themselves
        a.grad.assign(wp.array(a.grad.numpy() + c.numpy(), dtype=a.dtype, device=a.device))
    if 0 in loss_steps:
        model.seed(st0, _call_loss(loss, model, fields_of(st0), 0, nf)[1])
    init_tape.backward()
    return window_bytes


def gradient_of_run(case: str, loss: Callable, wrt=None, steps: int = 20, checkpoint_every: int | None = None,
                    dt: float | None = None, loss_at=None, initial: dict | None = None, scheme: str | None = None,
                    operators=None, **params) -> RunGradient:
    """The loss of a run of `steps` steps of a case and its gradient with respect to the inputs named in `wrt`
    (see the module docstring). ``initial``: numpy overrides of the case's inputs (e.g. {"bed": Z, "depth": h}),
    one value per fluid particle in the case's order; scalar parameters (g) as keyword parameters, as for
    :func:`~warp_sph.simulate`. ``wrt=None`` (default): every input the scheme's run has (one backward sweep gives
    them all); ``wrt=()`` runs the forward sweep only (the loss value and fields)."""
    steps, k = _checked_steps(loss, steps, checkpoint_every, dt)
    loss_steps = _steps_of(loss_at, steps)
    t_setup = time.perf_counter()
    solver, model, wrt, values = _step_model(case, scheme, operators, params, wrt, initial)
    solver.load(model.kernels)
    wp.synchronize_device(model.device)
    t0 = time.perf_counter()
    fields_of = _Fields(solver, model)
    init_tape = wp.Tape()
    st0 = model.initial(values, init_tape)
    st, value, checkpoints, dts, times = _forward(model, loss, fields_of, st0, steps, k, dt, loss_steps)
    final = fields_of(st)
    for name in getattr(model, "final_inputs", ()):  # inputs the final state is reported with (the bed)
        final[name] = np.asarray(values[name], dtype=np.float64).copy()
    wp.synchronize_device(model.device)
    t1 = time.perf_counter()
    state_bytes = sum(a.capacity for a in st.arrays)
    window_bytes = 0
    grads = {}
    if wrt:
        window_bytes = _backward(model, loss, fields_of, st0, init_tape, checkpoints, dts, times, steps, k,
                                 loss_steps)
        allg = model.input_gradients()
        grads = {w: allg[w] for w in wrt}
    wp.synchronize_device(model.device)
    t2 = time.perf_counter()
    ck_bytes = sum(sum(a.capacity for a in c.arrays) for c in checkpoints.values())
    return RunGradient(
        value=value, gradients=grads, fields=final, dt=np.asarray(dts, dtype=np.float64), time=float(times[-1]),
        steps=steps, checkpoint_every=k, loss_steps=loss_steps,
        seconds={"setup": t0 - t_setup, "forward": t1 - t0, "backward": t2 - t1},
        memory={"checkpoint_bytes": int(ck_bytes), "window_bytes": int(window_bytes), "state_bytes": int(state_bytes),
                "bound": "O(N_particles (steps / k + k)): ceil(steps / k) checkpoints of the state and one window of "
                         "k steps on a tape with its adjoints"},
        switch_margin=float(getattr(model, "switch_margin", float("inf"))),
    )
