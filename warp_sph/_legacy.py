"""The module paths of warp-sph 0.1, kept importable for one release (0.2) with a DeprecationWarning.

0.2 laid the core out in floors (base, neighbours, io, ops, run, tools). A user's ``import warp_sph.simulation``
or ``from warp_sph.registry import OperatorSpec`` still works: the old name is served by a module that holds
every public name of the modules its content moved to. ``warp_sph.neighbours`` and ``warp_sph.io`` are packages
now and need no shim. Where the old module's name is also a function of the user face (``warp_sph.study``,
``warp_sph.stability``, ``warp_sph.verify``, ``warp_sph.laplacian``), the shim is callable as that function, so
that importing it leaves the face working. New code imports from ``warp_sph`` (users) or ``warp_sph.plugin``
(plugin authors).
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
import types
import warnings

#: old module (below warp_sph) -> the modules its names moved to
MOVED = {
    "adjoint": ("ops.adjoint",),
    "adjoint_run": ("run.adjoint_run",),
    "config": ("base.config",),
    "errors": ("base.errors",),
    "evaluate": ("ops.evaluate",),
    "factory": ("ops.context", "ops.passes"),
    "gather": ("neighbours.gather",),
    "integrators": ("run.integrators",),
    "launch": ("base.launch",),
    "laplacian": ("ops.spec", "ops.weights", "ops.moments", "ops.laplacian"),
    "registry": ("base.registry", "ops.spec"),
    "results": ("io.results",),
    "rowsum": ("ops.rowsum", "ops.solve_report", "ops.rowsum_kernels", "ops.moment_kernels"),
    "runloop": ("run.loop", "run.progress"),
    "simulation": ("run.params", "run.specs", "run.simulate"),
    "solver": ("run.solver",),
    "stability": ("tools.stability", "tools.plot"),
    "study": ("tools.study", "tools.pairings", "tools.rows", "tools.analysis", "tools.plot", "tools.executors"),
    "timestep": ("base.failures", "run.clock"),
    "types": ("base.types",),
    "verify": ("tools.verify", "tools.verify_laplacians"),
}
#: old modules whose name is a function of the user face: the shim calls it
CALLABLE = {"laplacian": "laplacian", "stability": "stability", "study": "study", "verify": "verify"}


class _Shim(types.ModuleType):
    def __call__(self, *args, **kwargs):
        return getattr(self, CALLABLE[self.__name__.rsplit(".", 1)[1]])(*args, **kwargs)


class _Finder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    def find_spec(self, fullname, path=None, target=None):
        head, _, name = fullname.partition(".")
        if head == "warp_sph" and name in MOVED:
            return importlib.util.spec_from_loader(fullname, self)
        return None

    def create_module(self, spec):
        return _Shim(spec.name)

    def exec_module(self, module) -> None:
        old = module.__name__.rsplit(".", 1)[1]
        new = MOVED[old]
        warnings.warn(f"warp_sph.{old} is deprecated since warp-sph 0.2 and goes in 0.3: its names are in "
                      f"{', '.join('warp_sph.' + m for m in new)} (users: import them from warp_sph; plugin "
                      f"authors: from warp_sph.plugin)", DeprecationWarning, stacklevel=3)
        for m in new:
            mod = importlib.import_module("warp_sph." + m)
            module.__dict__.update({k: v for k, v in vars(mod).items() if not k.startswith("__")})
        module.__doc__ = f"Deprecated alias of {', '.join('warp_sph.' + m for m in new)} (warp-sph 0.1 layout)."


def install() -> None:
    if not any(isinstance(f, _Finder) for f in sys.meta_path):
        sys.meta_path.append(_Finder())
