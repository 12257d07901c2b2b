"""The operator registry: plugins arrive through the `warp_sph.operators` entry-point group.

The core never imports a plugin by name. Built-in operators are ordinary plugins declared in
pyproject.toml; a third-party package adds one the same way, or calls :func:`register_operator`.
Registering compiles nothing: kernels are built on demand by :mod:`warp_sph.factory`.
"""

from __future__ import annotations

import importlib.metadata
from dataclasses import dataclass, field, fields

from .errors import InputError, unknown_name

ENTRY_POINT_GROUP = "warp_sph.operators"

#: How the per-pair kernel gradient is formed (the factory owns both forms):
#:   "mean_h": grad W(x_ij, h_ij) with h_ij = (h_i + h_j)/2, so g_ji = -g_ij;
#:   "own_h":  the Lacome strong kernel xi^s_ij = dW/dr(r_ij, h_i) e_ij [+ dW/dh(r_ij, h_i) grad h_i],
#:             and g_ji = xi^s_ji with h_j, grad h_j (theory.md §2.5).
PAIR_GRADIENTS = ("mean_h", "own_h")


@dataclass(frozen=True)
class OperatorSpec:
    """A gradient operator: its pair term, what it needs and what it guarantees.

    ``pair`` is a ``wp.func`` (fi, fj, gi, gj, Bi, Bj) -> vec3 giving the contribution of neighbour j
    to D(f)_i before the weight w_j: gi is the pair kernel gradient seen from i (points from i to j),
    gj the one seen from j for the pair (j, i), Bi and Bj the correction matrices (identity unless
    ``needs_correction``). The factory sums w_j * pair(...) over neighbours.
    """

    name: str
    pair: object
    summary: str
    formula: str
    exact_constant: bool
    exact_linear: bool
    conservative: bool
    adjoint: str | None
    needs_grad_h: bool = False
    needs_correction: bool = False
    pair_gradient: str = "mean_h"
    needs_reverse: bool = False  # the pair term reads gj
    #: Optional ``wp.func`` (gi, gj, Bi, Bj) -> vec3: the antisymmetric pair gradient dW_ij (dW_ji = -dW_ij)
    #: that flux-form (Riemann) schemes multiply by a numerical flux G_ij, as in
    #: sum_j w_j 2 G_ij dW_ij. Only conservative operators have one; schemes refuse the others.
    flux_pair: object = None
    reference: str = ""
    extra: dict = field(default_factory=dict, compare=False)

    def __post_init__(self):
        if not self.name or not self.name.replace("_", "").isalnum():
            raise InputError(f"operator name {self.name!r} must be a non-empty identifier")
        if self.pair_gradient not in PAIR_GRADIENTS:
            raise InputError(f"operator {self.name!r}: pair_gradient must be one of {PAIR_GRADIENTS}")
        if self.needs_grad_h and self.pair_gradient != "own_h":
            raise InputError(f"operator {self.name!r}: needs_grad_h only makes sense with pair_gradient='own_h'")
        if self.flux_pair is not None and not self.conservative:
            raise InputError(f"operator {self.name!r}: a flux pair gradient is declared only by conservative operators")
        if self.exact_linear and not self.exact_constant:
            raise InputError(f"operator {self.name!r}: exact for linear fields implies exact for constants")

    def properties(self) -> dict:
        """The declared properties as a plain dict (for tables and JSON)."""
        keep = ("exact_constant", "exact_linear", "conservative", "adjoint", "needs_grad_h", "needs_correction",
                "pair_gradient")
        props = {f.name: getattr(self, f.name) for f in fields(self) if f.name in keep}
        props["flux_pair"] = self.flux_pair is not None
        return props


_REGISTRY: dict[str, OperatorSpec] = {}
_SOURCES: dict[str, str] = {}
_loaded = False


def register_operator(spec: OperatorSpec, source: str = "runtime") -> OperatorSpec:
    """Register an operator (what an entry point does on load). Re-registering the same spec is a no-op."""
    if not isinstance(spec, OperatorSpec):
        raise InputError(f"register_operator expects an OperatorSpec, got {type(spec).__name__}")
    _load_entry_points()
    old = _REGISTRY.get(spec.name)
    if old is not None and old is not spec:
        raise InputError(f"an operator named {spec.name!r} is already registered (from {_SOURCES[spec.name]})")
    _REGISTRY[spec.name] = spec
    _SOURCES[spec.name] = source
    return spec


def unregister_operator(name: str) -> None:
    """Remove a runtime-registered operator (entry-point operators come back on reload)."""
    _REGISTRY.pop(name, None)
    _SOURCES.pop(name, None)


def iter_plugins(group: str, kind: str, expected: type, named: bool = False):
    """Load every entry point of `group`: yields (entry point, objects), objects being the `expected`
    instances it provides (one, a list, or a factory returning either). A broken plugin names itself.
    named: each object's .name must be the entry point's name."""
    for ep in importlib.metadata.entry_points(group=group):
        try:
            obj = ep.load()
            if callable(obj) and not isinstance(obj, (expected, list, tuple)):
                obj = obj()
        except Exception as exc:
            raise InputError(f"{kind} plugin {ep.name!r} ({ep.value}) failed to load: {exc}") from exc
        objs = list(obj) if isinstance(obj, (list, tuple)) else [obj]
        if not objs or not all(isinstance(o, expected) for o in objs):
            raise InputError(f"{kind} plugin {ep.name!r} ({ep.value}) does not provide {expected.__name__} objects")
        for o in objs if named else ():
            if o.name != ep.name:
                raise InputError(f"{kind} plugin {ep.value} registers {o.name!r} under entry point {ep.name!r}")
        yield ep, objs


def _load_entry_points() -> None:
    global _loaded
    if _loaded:
        return
    _loaded = True
    for ep, specs in iter_plugins(ENTRY_POINT_GROUP, "operator", OperatorSpec, named=True):
        for spec in specs:
            if spec.name not in _REGISTRY:
                _REGISTRY[spec.name] = spec
                _SOURCES[spec.name] = f"entry point {ep.value}"


def operator_names() -> list[str]:
    """Names of every registered gradient operator."""
    _load_entry_points()
    return sorted(_REGISTRY)


def operator_info(name: str) -> OperatorSpec:
    """The declared properties of one operator (an :class:`OperatorSpec`; see ``.adjoint``)."""
    _load_entry_points()
    try:
        return _REGISTRY[name]
    except (KeyError, TypeError):
        raise unknown_name("operator", name, _REGISTRY) from None


def operator_source(name: str) -> str:
    operator_info(name)
    return _SOURCES[name]
