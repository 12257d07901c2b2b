"""The solver protocol: what a scheme's run state offers the core's run loop and integrators.

A scheme's ``build(case, params, operators)`` returns a :class:`Solver`: its device arrays, its right-hand side
``rates()`` (one evaluation, reachable from outside, e.g. to test conservation on it), the time-step choice, the
state vector its integrator advances, the diagnostics and fields it reports, and the failure record its health
kernel writes. The run loop (:class:`warp_sph.run.loop.RunLoop`) drives any Solver the same way.
"""

from __future__ import annotations

from ..base.errors import InputError, check_choice
from ..base.launch import load_kernels
from .integrators import INTEGRATORS


class Solver:
    """Base class of a scheme's run state. A subclass sets, in its constructor:

    ``clock`` (:class:`~warp_sph.plugin.DeviceClock`), ``failures`` (:class:`~warp_sph.plugin.FailureRecord`),
    ``state_vector`` (:class:`~warp_sph.plugin.StateVector`), ``state`` (name -> device array: what a
    checkpoint holds), ``particles`` (the count reported in particle-steps), and implements ``rates()``,
    ``choose_dt()``, ``record()`` and ``fields()``. ``integrator`` is chosen by name from ``integrators``.
    Every method that runs during a step launches device work only (the loop may record and replay it)."""

    #: integrator names this scheme accepts (the first is the default)
    integrators: tuple = ("verlet",)
    #: the registered scheme's name (set when the scheme builds it)
    scheme_name: str = ""

    def __init__(self, case, params: dict, operators: dict, device: str, dtype: str, integrator: str):
        self.case, self.params, self.operators = case, params, dict(operators)
        self.device, self.dtype = device, dtype
        check_choice("integrator", integrator, self.integrators)
        if integrator not in INTEGRATORS:
            raise InputError(f"unknown integrator {integrator!r}")
        self.integrator = INTEGRATORS[integrator]()
        self.compile_time = 0.0
        self.capture = True  # the step launches only kernels: the loop may record and replay it

    # ------------------------------------------------------------------- what a subclass provides

    def rates(self) -> None:
        """One right-hand-side evaluation of the current state into the rate arrays."""
        raise NotImplementedError

    def choose_dt(self) -> None:
        """Choose dt on the device from the last evaluation (``self.clock.choose(...)``)."""
        raise NotImplementedError

    def after_update(self) -> None:
        """After the integrator changed the state: derived variables, constraints (default: nothing)."""

    def end_of_step(self) -> None:
        """After the integrator's step: e.g. particle shifting, then the health check."""

    def record(self) -> dict:
        """One row of diagnostics (host values), read every ``diag_every`` steps."""
        raise NotImplementedError

    def monitors(self) -> list:
        """The accuracy monitors (:class:`warp_sph.run.monitors.Monitor`) on this run's diagnostics rows: what
        must hold for the run to be right, beyond not failing (default: none)."""
        return []

    def fields(self) -> dict:
        """The fields now, numpy, in the set-up's particle order."""
        raise NotImplementedError

    def dimensions(self) -> dict:
        """The physical dimension of each field and diagnostic, in base dimensions L, M, T written as H5MD unit
        strings ("L T-1", "M L-1 T-2", "1"); a key ending in ``*`` covers the names it starts (probes). Stored on
        every dataset of a run file, with the SI unit where the case is in SI (``warp_sph.io.units``).
        Default: none declared."""
        return {}

    def snapshot_fields(self) -> dict:
        """What an output snapshot keeps (default: every field)."""
        return self.fields()

    def summary(self, result) -> dict:
        """Terms compiled in, passes launched, options: recorded in the finished result."""
        return {}

    # ------------------------------------------------------------------------- the run loop's hooks

    def step(self) -> None:
        """One time step: the integrator advances the state (calling ``rates()``), then ``end_of_step()``."""
        self.integrator.step(self)
        self.end_of_step()

    def before_chunk(self, counter: int) -> None:
        """Before a chunk of steps (device work only, e.g. a sort by cell)."""

    def after_chunk(self, t: float) -> None:
        """After a chunk, on the host (e.g. a new gravity-ramp value)."""

    def after_restore(self, t: float) -> None:
        """After the state was restored from a checkpoint or the last good chunk."""

    def capture_key(self):
        """Host values baked into a recorded step plan besides t_stop (a change re-records)."""
        return None

    def dt_particle(self) -> int:
        """The slot whose bound limits dt (reported with a time-step collapse)."""
        return -1

    def particle_id(self, slot: int) -> int:
        """The set-up's number of the particle stored in a slot (schemes that sort their arrays)."""
        return slot

    # ---------------------------------------------------------------------------------- helpers

    def load(self, kernels) -> None:
        """Compile (or load) kernels before the run, adding the time to ``compile_time``."""
        grid = getattr(self, "grid", None)
        self.compile_time += load_kernels(list(kernels), self.device, grid)
