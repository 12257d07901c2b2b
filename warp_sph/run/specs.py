"""The scheme and case contracts (:class:`SchemeSpec`, :class:`CaseSpec`) and their registries.

Schemes register through the entry-point group ``warp_sph.schemes`` and cases through ``warp_sph.cases`` (an
entry point may give one :class:`CaseSpec` or a list of them), exactly as an outside package would add its own;
the core names no scheme or case. A case is a declaration (geometry, physics, parameters with defaults,
reference solution, named errors); a scheme turns a case and a choice of operators (by slot) into a
:class:`~warp_sph.solver.Solver`, which the core's run loop advances (or, for a scheme that is not time-stepped,
into a :class:`~warp_sph.results.RunResult` directly).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

from ..base.errors import InputError
from ..base.registry import Registry
from ..io.results import RunResult
from ..ops.spec import laplacian_info, operator_info
from .params import COMMON_PARAMS, LOOP_PARAMS, SPH_PARAMS, param_table

#: the kinds of plugin an operator slot can take, each with the lookup of its registry
SLOT_KINDS = {"gradient": operator_info, "laplacian": laplacian_info}


@dataclass(frozen=True)
class Validation:
    """What a case's validation matrix row checks (``warp-sph validate``): the primary error at the finest of its
    resolutions against ``tolerance``, with where the bound comes from (``source``: analytic, experiment,
    converged reference, and why this number); ``quick``: three or more dx, coarse to fine, for the quick matrix
    (CPU, the CI; empty: a case for the full matrix only, a 3-D one); ``full``: the full matrix's (default: quick).
    ``exact``: the error is round-off (a well-balanced lake at rest): no refinement is asked of it.
    ``sensitivity``: where the flow amplifies round-off (chaotic particle motion), the relative spread of the
    primary error measured under a perturbation of the initial positions by 1e-13 dx, with ``sensitivity_source``
    saying how it was measured: a rerun on another CPU or device reproduces the page to this, not to the digit."""

    tolerance: float
    source: str
    quick: tuple = ()
    full: tuple = ()
    exact: bool = False
    sensitivity: float = 0.0
    sensitivity_source: str = ""


@dataclass(frozen=True)
class CaseSpec:
    """A case: which scheme runs it, its parameters, how to set it up and what it reports.

    ``params`` maps names to :class:`Param` declarations (or ``(default, description)`` tuples); the common
    ones are added. ``check(params)``, where given, refuses combinations the ranges cannot express (a dx larger
    than the domain) with an InputError; it runs before anything is built.

    ``errors(result, params)`` returns every name of ``error_names`` (errors against the case's reference: lower is
    better; NaN where the run does not reach what the error measures) and of ``measure_names`` (quantities that are
    not errors: positions, fitted rates, reference values, end times). ``primary`` is the error studies rank and
    fit orders on unless another is asked for (default: the first error). ``units`` states the unit system
    of its parameters ("SI" or the reference scales of a nondimensional case)."""

    name: str
    scheme: str
    summary: str
    params: dict  # case-specific name -> Param or (default, description); common ones are added
    setup: Callable[[dict], Any]  # params -> scheme-specific set-up
    errors: Callable[[Any, dict], dict]  # (result, params) -> {name: value} for the errors and the measures
    error_names: tuple = ()
    reference: str = ""
    measure_names: tuple = ()
    primary: str = ""
    check: Callable[[dict], None] | None = None  # params -> raises InputError for inconsistent combinations
    #: the unit system the case's parameters are in: "SI", or the reference scales of a nondimensional case in
    #: words ("lengths in the period L, velocities in U, densities in rho0"); stored with every run file
    #: (warp_sph/io/units.py). Empty: unstated (the fields still carry their dimensions).
    units: str = ""
    #: the validation matrix's row (warp_sph/tools/validate.py); None: the case is not in the matrix
    validation: Validation | None = None

    def __post_init__(self):
        if self.primary and self.primary not in self.error_names:
            raise InputError(f"case {self.name!r}: primary error {self.primary!r} is not one of its errors "
                             f"{self.error_names}")
        if set(self.error_names) & set(self.measure_names):
            raise InputError(f"case {self.name!r}: a name is declared both as an error and as a measure")

    @property
    def primary_error(self) -> str | None:
        """The error studies rank and fit orders on: ``primary``, else the first declared error (None if none)."""
        return self.primary or (self.error_names[0] if self.error_names else None)

    def all_params(self) -> dict:
        """name -> Param: the common parameters with this case's declarations over them."""
        return param_table(COMMON_PARAMS, self.params)

    def evaluate(self, res, params: dict) -> tuple[dict, dict]:
        """(errors, measures) of a finished run, checked against the declared names."""
        values = self.errors(res, params)
        declared = set(self.error_names) | set(self.measure_names)
        if set(values) != declared:
            raise RuntimeError(f"case {self.name!r} reports {sorted(values)} but declares errors "
                               f"{sorted(self.error_names)} and measures {sorted(self.measure_names)}")
        return ({k: float(values[k]) for k in self.error_names}, {k: float(values[k]) for k in self.measure_names})


@dataclass(frozen=True)
class SchemeSpec:
    """A scheme: its operator slots with defaults, its pairing rules, its parameters, and ``build`` (case, params,
    operators) -> Solver; a scheme that is not time-stepped gives ``run`` (case, params, operators) -> RunResult.

    ``primary_slot`` is the slot a bare operator name sets (``simulate(operators="name")``, ``warp-sph run
    --operator``, the operators of a study; default: the first slot). ``fields`` names what its solver's
    ``fields()`` returns, so that ``output_fields`` is checked before anything is built (empty: checked against
    the solver's fields once it is built)."""

    name: str
    summary: str
    slots: dict  # slot -> (default operator, description)
    check_operators: Callable[[dict, dict], None]  # (operators by slot, params) -> raises InputError
    build: Callable[..., Any] = None
    params: dict = field(default_factory=dict)  # scheme options every case of it accepts
    primary_slot: str = ""  # the slot a bare operator name sets (default: the first slot)
    run: Callable[..., RunResult] = None
    time_stepped: bool = True
    fields: tuple = ()  # the names of the solver's fields() (output_fields is checked against them)
    #: slot -> the kind of plugin it takes, a key of SLOT_KINDS (slots not named here take gradient operators)
    slot_kinds: dict = field(default_factory=dict)
    #: other schemes whose cases this one runs (their set-up objects are what its build() takes)
    case_schemes: tuple = ()
    #: (case, params) -> (particles, dimension) estimated before anything is built (None: not estimated)
    particles: Callable[..., tuple] | None = None
    #: device bytes per particle of a run, by dimension (what the memory check multiplies the estimate by)
    bytes_per_particle: dict = field(default_factory=dict)

    def runs_cases_of(self, scheme: str) -> bool:
        """Whether this scheme runs the cases registered for `scheme` (its own, or one of ``case_schemes``)."""
        return scheme == self.name or scheme in self.case_schemes

    def __post_init__(self):
        if (self.build is None) == (self.run is None):
            raise InputError(f"scheme {self.name!r}: give exactly one of build (a time-stepped scheme: returns a "
                             f"Solver) and run (returns a RunResult)")
        object.__setattr__(self, "time_stepped", self.build is not None)
        for slot, kind in self.slot_kinds.items():
            if slot not in self.slots or kind not in SLOT_KINDS:
                raise InputError(f"scheme {self.name!r}: slot_kinds names {slot!r}: {kind!r}; slots are "
                                 f"{sorted(self.slots)}, kinds {sorted(SLOT_KINDS)}")

    def slot_kind(self, slot: str) -> str:
        """The kind of plugin a slot takes ("gradient" or "laplacian")."""
        return self.slot_kinds.get(slot, "gradient")

    def slot_spec(self, slot: str, name: str):
        """The spec of the plugin `name` for `slot`, looked up in the slot's own registry (unknown names refused
        with the list of that registry)."""
        kind = self.slot_kind(slot)
        try:
            return SLOT_KINDS[kind](name)
        except InputError:
            for other, lookup in SLOT_KINDS.items():  # a plugin of the other kind: say so, and which slot takes it
                if other != kind:
                    try:
                        lookup(name)
                    except InputError:
                        continue
                    takes = [s for s in self.slots if self.slot_kind(s) == other]
                    verb = "takes" if len(takes) == 1 else "take"
                    raise InputError(f"{name!r} is a {other} plugin, not a {kind} one: the {slot!r} slot of "
                                     f"scheme {self.name!r} takes a {kind}" + (f"; {', '.join(takes)} {verb} a "
                                                                               f"{other}" if takes else "")) from None
            raise

    def primary(self) -> str:
        """The primary slot: the one a bare operator name sets (``primary_slot``, else the first slot)."""
        return self.primary_slot or next(iter(self.slots))

    def all_params(self) -> dict:
        """name -> Param: the core's particle (and, time-stepped, loop) parameters with the scheme's over them."""
        return param_table(SPH_PARAMS, LOOP_PARAMS if self.time_stepped else {}, self.params)


SCHEMES = Registry("scheme", "warp_sph.schemes", SchemeSpec)


CASES = Registry("case", "warp_sph.cases", CaseSpec, named=False)


def register_scheme(spec: SchemeSpec) -> SchemeSpec:
    """Register a scheme at run time (what an entry point of ``warp_sph.schemes`` does on load).

    Returns:
        `spec`. Re-registering the same object is a no-op.

    Raises:
        InputError: `spec` is not a :class:`SchemeSpec`, or another scheme has its name.
    """
    return SCHEMES.add(spec)


def register_case(spec: CaseSpec) -> CaseSpec:
    """Register a case at run time (what an entry point of ``warp_sph.cases`` does on load).

    Returns:
        `spec`. Re-registering the same object is a no-op.

    Raises:
        InputError: `spec` is not a :class:`CaseSpec`, or another case has its name.
    """
    return CASES.add(spec)


def unregister_case(name: str) -> None:
    """Remove a case; an unknown name is ignored (entry-point cases come back in a new process)."""
    CASES.remove(name)


def unregister_scheme(name: str) -> None:
    """Remove a scheme; an unknown name is ignored (entry-point schemes come back in a new process)."""
    SCHEMES.remove(name)


def scheme_names() -> list[str]:
    """Names of every registered scheme, sorted."""
    return SCHEMES.names()


def case_names() -> list[str]:
    """Names of every registered case, sorted."""
    return CASES.names()


def get_scheme(name: str) -> SchemeSpec:
    """The registered scheme of that name (its slots, options and parameters).

    Raises:
        InputError: no scheme has that name (the message suggests the closest registered ones).
    """
    return SCHEMES.get(name)


def get_case(name: str) -> CaseSpec:
    """The registered case of that name (its scheme, parameters, errors and measures).

    Raises:
        InputError: no case has that name (the message suggests the closest registered ones).
    """
    return CASES.get(name)


def scaled_count(case, params: dict, count) -> tuple[int, int]:
    """(particles, dimension) of a case at params["dx"] without building it: its set-up at a coarser spacing
    dx K (K from 64 down, the first the case accepts whose set has 2000 particles or more, or whose estimate is
    small) scaled by K^dim; ``count(setup) -> (particles, dim)`` reads a set-up. Walls scale as K^(dim-1), so the
    estimate errs on the large side. (0, 0) where no coarse set-up is accepted."""
    dx = float(params["dx"])
    est = (0, 0)
    for K in (64, 32, 16, 8, 4, 2, 1):
        q = dict(params, dx=dx * K, jitter=0.0)
        try:
            if case.check is not None:
                case.check(q)
            n, dim = count(case.setup(q))
        except InputError:
            continue
        est = (int(n) * K**dim, dim)
        if n >= 2000 or est[0] <= 2_000_000:
            return est
    return est
