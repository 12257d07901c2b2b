"""Parameters: one declaration per parameter (:class:`Param`: default, type, range or choices,
description), one validator, and the tables every case and scheme shares (the run loop's, SPH's, the common ones)."""

from __future__ import annotations

import difflib
import math
import numbers
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..base.errors import InputError
from ..kernels import kernel_names

#: Words a boolean parameter accepts (anything else is refused)
TRUE_WORDS = ("true", "1", "yes", "on")


FALSE_WORDS = ("false", "0", "no", "off")


def parse_bool(name: str, value) -> bool:
    """A boolean from True/False, 1/0 or the words true/false, yes/no, on/off (any case); anything else is
    refused, so that a typo never silently becomes False."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, numbers.Integral) and int(value) in (0, 1):
        return bool(value)
    if isinstance(value, str):
        word = value.strip().lower()
        if word in TRUE_WORDS:
            return True
        if word in FALSE_WORDS:
            return False
    raise InputError(f"parameter {name!r} must be a boolean (true/false, yes/no, on/off or 1/0), got {value!r}")


def guess_value(text: str):
    """The value of an untyped command-line string: an int, a float, else the text itself (a parameter's
    declared type decides where one is declared; see :meth:`Param.coerce`)."""
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    return text


@dataclass(frozen=True)
class Param:
    """One parameter: its default, what it means, and the values it accepts.

    ``type`` is bool, int, float or str (default: the default's type; None with a None default: anything).
    ``choices`` is a tuple of allowed values or a callable returning them (registry names); ``low``/``high``
    bound the value inclusively, ``gt``/``lt`` exclusively; floats must be finite unless ``finite=False``.
    Wherever parameters are declared, the older ``(default, description)`` tuple is accepted too: it takes
    the type of its default and, where it overrides a declared Param (a case changing a scheme default), that
    Param's range."""

    default: Any
    description: str = ""
    type: Any = None
    choices: Any = None
    low: float | None = None
    high: float | None = None
    gt: float | None = None
    lt: float | None = None
    finite: bool = True

    def __post_init__(self):
        if self.type is None and self.default is not None:
            object.__setattr__(self, "type", type(self.default))

    def options(self) -> tuple | None:
        """The allowed values (``choices`` called where it is a callable), or None where any value in range is."""
        if self.choices is None:
            return None
        return tuple(self.choices() if callable(self.choices) else self.choices)

    def describe(self) -> str:
        """The accepted values in words: 'an integer >= 0', 'a number in [0, 0.5)', 'one of 'a' or 'b''."""
        opts = self.options()
        if opts is not None:
            return ", ".join(repr(o) for o in opts[:-1]) + f" or {opts[-1]!r}" if len(opts) > 1 else repr(opts[0])
        if self.type is bool:
            return "a boolean (true/false, yes/no, on/off or 1/0)"
        what = {int: "an integer", float: "a number", str: "text"}.get(self.type, "a value")
        lo = f"[{self.low:g}" if self.low is not None else (f"({self.gt:g}" if self.gt is not None else None)
        hi = f"{self.high:g}]" if self.high is not None else (f"{self.lt:g})" if self.lt is not None else None)
        if lo and hi:
            return f"{what} in {lo}, {hi}"
        if lo:
            return f"{what} {'>=' if self.low is not None else '>'} {lo[1:]}"
        if hi:
            return f"{what} {'<=' if self.high is not None else '<'} {hi[:-1]}"
        return what + (" (finite)" if self.type is float and self.finite else "")

    def _refuse(self, name: str, value, why: str = "") -> InputError:
        what = f" ({self.description})" if self.description else ""
        default = f"; the default is {self.default!r}" if self.default is not None else ""
        hint = ""
        opts = self.options()
        if opts is not None and isinstance(value, str):
            close = difflib.get_close_matches(value, [str(o) for o in opts], n=1, cutoff=0.6)
            hint = f". Did you mean {close[0]!r}?" if close else ""
        return InputError(f"parameter {name} must be {self.describe()}{what}, got {value!r}{why}{default}{hint}")

    def coerce(self, name: str, value):
        """The value converted to the declared type and checked against the declared range or choices; raises
        InputError naming the parameter, what it accepts and its default."""
        if value is None:
            if self.default is None:
                return None
            raise self._refuse(name, value)
        given = value
        t = self.type
        if t is bool:
            try:
                value = parse_bool(name, value)
            except InputError:
                raise self._refuse(name, value) from None
        elif t is int:
            v = value
            if isinstance(v, str):
                v = guess_value(v.strip())
            if isinstance(v, bool) or not isinstance(v, numbers.Real):
                raise self._refuse(name, value)
            if not isinstance(v, numbers.Integral):
                if not (math.isfinite(v) and float(v).is_integer()):
                    raise self._refuse(name, value, " (not a whole number)")
            value = int(v)
        elif t is float:
            v = value
            if isinstance(v, str):
                v = guess_value(v.strip())
            if isinstance(v, bool) or not isinstance(v, numbers.Real):
                raise self._refuse(name, value)
            value = float(v)
            if value != value:
                raise InputError(f"parameter {name} is NaN; give {self.describe()}")
            if self.finite and not math.isfinite(value):
                raise self._refuse(name, value, " (not finite)")
        elif t is str:
            if isinstance(value, bool) or not isinstance(value, (str, numbers.Real)):
                raise self._refuse(name, value)
            value = str(value)
        elif isinstance(value, str):  # undeclared type: the command line's text as a number where it is one
            value = guess_value(value)
        if isinstance(value, float) and value != value:
            raise InputError(f"parameter {name} is NaN; give a number")
        opts = self.options()
        if opts is not None and value not in opts:
            raise self._refuse(name, given)
        if isinstance(value, numbers.Real) and not isinstance(value, bool):
            if ((self.low is not None and not value >= self.low) or (self.high is not None and not value <= self.high)
                    or (self.gt is not None and not value > self.gt) or (self.lt is not None and not value < self.lt)):
                raise self._refuse(name, given)
        return value


def as_param(spec, base: Param | None = None) -> Param:
    """A Param from a Param or a (default, description) tuple; a tuple overriding `base` keeps base's range."""
    if isinstance(spec, Param):
        return spec
    default, description = (tuple(spec) + ("",))[:2]
    if base is not None:
        return replace(base, default=default, description=description or base.description,
                       type=base.type if base.type is not None else (type(default) if default is not None else None))
    return Param(default, description, finite=False)


def param_table(*layers: dict) -> dict:
    """name -> Param of declaration layers, later layers overriding earlier ones (a tuple keeps the range of
    the Param it overrides)."""
    out: dict = {}
    for layer in layers:
        for k, v in layer.items():
            out[k] = as_param(v, out.get(k))
    return out


def _kernel_choices():
    return kernel_names()


#: Parameters every case accepts
COMMON_PARAMS = {
    "dx": Param(None, "initial particle spacing (case default if omitted)", float, gt=0.0),
    "t_end": Param(None, "end time in seconds (case default if omitted)", float, gt=0.0),
    "jitter": Param(0.0, "initial position noise, as a fraction of dx", float, low=0.0, lt=0.5),
    "dtype": Param("float64", "float32 or float64", str, choices=("float32", "float64")),
    "device": Param(None, "Warp device (cpu, cuda, ...)", str),
    "seed": Param(0, "seed of the random initial noise", int, low=0),
    "output": Param("", "HDF5 run file to write (with an .xdmf beside it for ParaView); empty: none", str),
    "output_interval": Param(0.0, "time between field snapshots: the output times are k * interval (0: final "
                                  "fields only)", float, low=0.0),
    "output_fields": Param("", "comma-separated fields to snapshot (empty: all)", str),
    "output_format": Param("xdmf", "files beside the HDF5 run file: xdmf (an .xdmf index into it), vtu (also "
                                   "one .vtu file per output time and a .pvd series, through meshio) or h5md (also "
                                   "the trajectory in the H5MD layout, <run>.h5md)", str,
                           choices=("xdmf", "vtu", "h5md")),
    "output_dtype": Param("auto", "floating type of the stored fields: auto (the run's dtype), float32 or "
                                  "float64", str, choices=("auto", "float32", "float64")),
    "checkpoint": Param("", "checkpoint file, rewritten atomically every checkpoint_every steps and at the end",
                        str),
    "checkpoint_every": Param(0, "steps between checkpoints (0: only at the end)", int, low=0),
    "restart": Param("", "continue from this checkpoint (case, operators and parameters come from it)", str),
    "overwrite": Param(False, "replace an existing output or checkpoint file of another run (default: refuse; a "
                              "restart may always write into the files of the run it continues)", bool),
    "progress": Param(False, "print progress (t, % of t_end, elapsed time, ETA) to stderr (the API's default: off; "
                             "the command line shows it on a terminal unless --no-progress or --json)", bool),
    "max_energy_growth": Param(0.0, "fail when the kinetic energy exceeds this factor times its largest earlier "
                                    "value (0: off; for cases without energy input)", float, low=0.0),
}


#: Parameters of every scheme's particle discretisation (a scheme may change a default)
SPH_PARAMS = {
    "kernel": Param("wendland_c2", "smoothing kernel", str, choices=_kernel_choices),
    "h_factor": Param(1.3, "smoothing length / dx", float, gt=0.0),
}


#: The neighbour-list option of the particle schemes that move their particles (wcsph, sph_ale)
NEIGHBOUR_SKIN = Param(0.15, "neighbour list: every pass iterates a list of the j within (1 + skin) times the search "
                             "radius, refilled on the device when a particle has moved by half the skin (same pairs, "
                             "another summation order than the grid's: round-off differences); the default 0.15 won "
                             "on both devices (bench/README.md: dam-break step 1.41x on an H100, 1.5x per simulated "
                             "second on a 2-core CPU) at capacity x 4 B per particle (40 slots in 2-D, ~142 in 3-D); "
                             "0: every pass queries the grid (the least memory; the differentiable runs always do, "
                             "and a list that would not fit, past 2^29 particles or half the device's free memory, "
                             "falls back to it with a warning)",
                       float, low=0.0, high=2.0)

#: How the particle schemes (wcsph, sph_ale, shallow_water) find neighbours: Warp's HashGrid or the own cells
NEIGHBOUR_SEARCH = Param("hashgrid", "how neighbours are found: hashgrid (Warp's wp.HashGrid, the default) or "
                                     "cells (the library's own counting-sort grid, gated on the device between "
                                     "neighbour-list refills); the same pairs in the same order: bit-identical "
                                     "results on the CPU, round-off differences on CUDA (the two kernels' code "
                                     "contracts into FMAs differently; bench/README.md compares their speed)", str,
                         choices=("hashgrid", "cells"))


#: The neighbour grid's cells per search radius of the particle schemes (wcsph, sph_ale)
CELL_DIVISIONS = Param(1, "neighbour grid cells per search radius along each axis: 1 (3 x 3 (x 3) cells walked per "
                          "query) or 2 (cells of half the radius, 5 x 5 (x 5) cells: fewer candidates); the pairs "
                          "never depend on it, the summation order does (bench/PROFILING.md, --cell-divisions)",
                       int, low=1, high=4)


#: Parameters of the core's run loop, for every time-stepped scheme (a scheme may change a default)
LOOP_PARAMS = {
    "max_steps": Param(0, "stop after this many steps of this run (0: run to t_end)", int, low=0),
    "diag_every": Param(20, "steps between diagnostics and health checks", int, low=1, high=100_000),
    "dt_min": Param(1e-12, "a smaller time step before t_end is a failure", float, gt=0.0),
    "dt_max": Param(1.0, "largest time step", float, gt=0.0),
    "monitors": Param("on", "the scheme's accuracy monitors (mass, energy, walls, signal speed, ...: "
                            "docs/monitors.md), checked on every diagnostics row: on, or off (a run that breaks one "
                            "ends 'suspect')", str, choices=("on", "off")),
    "strict": Param(False, "a broken accuracy monitor fails the run at that row (default: the run goes on and "
                           "ends 'suspect')", bool),
}


#: Parameters that are about running, not about the numbers: a restart may change them without a warning
RUN_CONTROL = ("t_end", "max_steps", "output", "output_fields", "output_format", "output_dtype", "checkpoint",
               "checkpoint_every", "restart", "progress", "device", "max_energy_growth", "dt_min", "overwrite",
               "monitors", "strict")


#: Parameters a restart does not take from its checkpoint (the files of the first run are not replaced)
NOT_INHERITED = ("output", "checkpoint", "restart", "progress", "overwrite")
