"""Registries of named plugins, and the operator contract.

One :class:`Registry` type serves operators, smoothing kernels, schemes and cases. A registry fills itself from
an entry-point group the first time it is read, so a plugin of an installed package (built-in ones included)
registers exactly as a third party's would; :meth:`Registry.add` registers at run time and
:meth:`Registry.remove` takes a name out again. Registering compiles nothing: kernels are built on demand.

The operator contract (:class:`OperatorSpec`): a ``wp.func`` pair term ``pair(f_i, f_j, p)`` of the field values
and the pair context ``p`` (a struct the factory fills: x_ij, r, h_i, h_j, w_i, w_j, g_ij, g_ji, B_i, B_j, W_ij;
see :func:`warp_sph.factory.pair_context`), the properties the operator guarantees, and its adjoint partner.
What the pair term needs beyond the geometry (the reverse gradient g_ji, the correction matrices, the kernel
value, the own weight) is read off the attributes its source uses, so a plugin cannot forget to ask for it; a
declared need that contradicts the source is refused.
"""

from __future__ import annotations

import ast
import importlib.metadata
import inspect
import textwrap
from dataclasses import dataclass, field, fields

from .errors import InputError, unknown_name


class Registry:
    """Named specs of one kind, filled from an entry-point group on first use.

    kind: what the specs are, for messages ("operator"); group: the entry-point group (None: runtime only);
    spec_type: the class every entry must be; named: each entry point's name must equal its spec's name."""

    def __init__(self, kind: str, group: str | None, spec_type: type, named: bool = True):
        self.kind, self.group, self.spec_type, self.named = kind, group, spec_type, named
        self._specs: dict = {}
        self._sources: dict = {}
        self._loaded = group is None

    def _load(self) -> None:
        if not self._loaded:
            self._loaded = True
            self.refresh()

    def refresh(self) -> None:
        """Read the entry-point group again and add what is new (a package installed after the first read)."""
        if self.group is None:
            return
        for ep in importlib.metadata.entry_points(group=self.group):
            try:
                obj = ep.load()
                if callable(obj) and not isinstance(obj, (self.spec_type, list, tuple)):
                    obj = obj()
            except Exception as exc:
                raise InputError(f"{self.kind} plugin {ep.name!r} ({ep.value}) failed to load: {exc}") from exc
            objs = list(obj) if isinstance(obj, (list, tuple)) else [obj]
            if not objs or not all(isinstance(o, self.spec_type) for o in objs):
                raise InputError(f"{self.kind} plugin {ep.name!r} ({ep.value}) does not provide "
                                 f"{self.spec_type.__name__} objects")
            for o in objs:
                if self.named and o.name != ep.name:
                    raise InputError(f"{self.kind} plugin {ep.value} registers {o.name!r} under entry point "
                                     f"{ep.name!r}")
                if o.name not in self._specs:
                    self._specs[o.name] = o
                    self._sources[o.name] = f"entry point {ep.value}"

    def add(self, spec, source: str = "runtime"):
        """Register `spec`; registering the same object again is a no-op, another one under a taken name is
        refused."""
        if not isinstance(spec, self.spec_type):
            raise InputError(f"a {self.kind} must be a {self.spec_type.__name__}, got {type(spec).__name__}")
        self._load()
        old = self._specs.get(spec.name)
        if old is not None and old is not spec:
            raise InputError(f"a {self.kind} named {spec.name!r} is already registered (from "
                             f"{self._sources[spec.name]})")
        self._specs[spec.name] = spec
        self._sources[spec.name] = source
        return spec

    def remove(self, name: str) -> None:
        """Take a name out (entry-point specs come back in a new process)."""
        self._load()
        self._specs.pop(name, None)
        self._sources.pop(name, None)

    def get(self, name):
        self._load()
        try:
            return self._specs[name]
        except (KeyError, TypeError):
            raise unknown_name(self.kind, name, self._specs) from None

    def names(self) -> list:
        self._load()
        return sorted(self._specs)

    def values(self) -> list:
        return [self._specs[n] for n in self.names()]

    def source(self, name: str) -> str:
        self.get(name)
        return self._sources[name]

    def __contains__(self, name) -> bool:
        self._load()
        return name in self._specs


# --------------------------------------------------------------------------------------------- operators

#: How the per-pair kernel gradient g_ij is formed (the factory owns both forms):
#:   "mean_h": grad W(x_ij, h_ij) with h_ij = (h_i + h_j)/2, so g_ji = -g_ij;
#:   "own_h":  the Lacome strong kernel xi^s_ij = dW/dr(r_ij, h_i) e_ij [+ dW/dh(r_ij, h_i) grad h_i],
#:             and g_ji = xi^s_ji with h_j, grad h_j (docs/theory.md §2.5).
PAIR_GRADIENTS = ("mean_h", "own_h")

#: pair-context fields a pair term may read besides the geometry, and the need each one implies
CONTEXT_NEEDS = {"g_ji": "reverse", "B_i": "correction", "B_j": "correction", "W_ij": "kernel_value",
                 "w_i": "own_weight", "q_i": "row_sum_solve", "q_j": "row_sum_solve", "psi_ij": "row_sum_solve",
                 "Q_i": "moment_solve", "Q_j": "moment_solve"}
CONTEXT_FIELDS = ("x_ij", "r", "h_i", "h_j", "w_j", "g_ij") + tuple(CONTEXT_NEEDS)


def context_reads(func, arg: int) -> set | None:
    """The attributes that the `arg`-th parameter of a wp.func (or Python function) is read through, from its
    source; None where the source cannot be read."""
    py = getattr(func, "func", func)
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(py)))
    except (OSError, TypeError, SyntaxError):
        return None
    fn = next((n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)), None)
    if fn is None or len(fn.args.args) <= arg:
        return None
    name = fn.args.args[arg].arg
    return {n.attr for n in ast.walk(fn) if isinstance(n, ast.Attribute) and isinstance(n.value, ast.Name)
            and n.value.id == name}


@dataclass(frozen=True)
class OperatorSpec:
    """A gradient operator: its pair term, what it guarantees and its adjoint partner.

    ``pair`` is a ``wp.func`` (f_i, f_j, p) -> vec3 giving the contribution of neighbour j to D(f)_i before the
    weight w_j (the factory sums w_j * pair(f_i, f_j, p) over the neighbours); p is the pair context, whose
    g_ij is the pair kernel gradient seen from i (it points from i to j) and g_ji the one seen from j.
    ``flux_pair`` (conservative operators only) is a ``wp.func`` (p) -> vec3: the antisymmetric pair gradient
    A_ij = -A_ji that flux-form (Riemann) schemes multiply by a numerical flux G_ij, as in sum_j w_j 2 G_ij A_ij.

    needs_reverse / needs_correction / needs_row_sum are derived from the attributes the pair terms read (g_ji;
    B_i, B_j; q_i, q_j, psi_ij); give the first two only for a pair term whose source cannot be read, where they are
    required. An operator that reads q is corrected so that its flux pair gradient sums to zero over every
    particle's neighbours (a row-sum solve, :mod:`warp_sph.rowsum`); it must declare that flux_pair. One that also
    reads the per-particle matrices Q_i, Q_j (needs_moments) has them solved for first, so that its first moments
    sum_j w_j A_ij (x_j - x_i)^T come to the identity in regularised least squares (the first-moment correction).

    closed_sets_only names declared properties that hold only where every particle's support is complete (periodic
    sets, or walls that complete it): at a free surface no operator can be both conservative and exact for
    constants without boundary terms, and verify reports such properties there as measured, not as declared."""

    name: str
    pair: object
    summary: str
    formula: str
    exact_constant: bool
    exact_linear: bool
    conservative: bool
    adjoint: str | None
    needs_grad_h: bool = False
    needs_correction: bool | None = None
    pair_gradient: str = "mean_h"
    needs_reverse: bool | None = None
    flux_pair: object = None
    reference: str = ""
    closed_sets_only: tuple = ()
    needs_row_sum: bool = False  # derived: the pair terms read q_i, q_j, psi_ij (or Q_i, Q_j)
    needs_moments: bool = False  # derived: the pair terms read Q_i, Q_j (the first-moment correction)
    #: context fields the pair terms read (derived)
    reads: frozenset = field(default=frozenset(), compare=False)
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
        reads = context_reads(self.pair, 2)
        if self.flux_pair is not None:
            flux = context_reads(self.flux_pair, 0)
            reads = None if reads is None or flux is None else reads | flux
        if reads is None:
            if self.needs_reverse is None or self.needs_correction is None:
                raise InputError(f"operator {self.name!r}: the source of its pair term cannot be read, so declare "
                                 f"needs_reverse and needs_correction (does it read p.g_ji, p.B_i or p.B_j?)")
            reads = set(CONTEXT_FIELDS[:6])
            reads |= {"g_ji"} if self.needs_reverse else set()
            reads |= {"B_i", "B_j"} if self.needs_correction else set()
        unknown = sorted(reads - set(CONTEXT_FIELDS))
        if unknown:
            raise InputError(f"operator {self.name!r}: its pair term reads {', '.join('p.' + u for u in unknown)}, "
                             f"which the pair context does not have (fields: {', '.join(CONTEXT_FIELDS)})")
        derived = {"needs_reverse": "g_ji" in reads, "needs_correction": bool(reads & {"B_i", "B_j"})}
        for k, v in derived.items():
            declared = getattr(self, k)
            if declared is not None and bool(declared) != v:
                what = "reads" if v else "does not read"
                raise InputError(f"operator {self.name!r} declares {k}={declared} but its pair term {what} "
                                 f"{'p.g_ji' if k == 'needs_reverse' else 'p.B_i / p.B_j'}; drop the declaration "
                                 f"(it is derived from the source)")
            object.__setattr__(self, k, v)
        object.__setattr__(self, "reads", frozenset(reads))
        object.__setattr__(self, "needs_moments", bool(reads & {"Q_i", "Q_j"}))
        object.__setattr__(self, "needs_row_sum", bool(reads & {"q_i", "q_j", "psi_ij"}) or self.needs_moments)
        if self.needs_row_sum and self.flux_pair is None:
            raise InputError(f"operator {self.name!r} reads the row-sum correction q but declares no flux_pair: the "
                             f"correction is solved for its flux pair gradient, so declare it")
        for prop in self.closed_sets_only:
            if prop not in ("exact_constant", "exact_linear", "conservative"):
                raise InputError(f"operator {self.name!r}: closed_sets_only names {prop!r}; use exact_constant, "
                                 f"exact_linear or conservative")

    @property
    def differentiable(self) -> bool:
        """Whether vjp and differentiable runs support it: not with the first-moment correction (the adjoint of
        its regularised two-stage solve is not written; the row-sum solve's is)."""
        return not self.needs_moments

    def properties(self) -> dict:
        """The declared properties as a plain dict (for tables and JSON)."""
        keep = ("exact_constant", "exact_linear", "conservative", "adjoint", "needs_grad_h", "needs_correction",
                "needs_row_sum", "needs_moments", "pair_gradient", "closed_sets_only")
        props = {f.name: getattr(self, f.name) for f in fields(self) if f.name in keep}
        props["flux_pair"] = self.flux_pair is not None
        props["differentiable"] = self.differentiable
        return props


OPERATORS = Registry("operator", "warp_sph.operators", OperatorSpec)
ENTRY_POINT_GROUP = OPERATORS.group


def register_operator(spec: OperatorSpec, source: str = "runtime") -> OperatorSpec:
    """Register an operator (what an entry point does on load). Re-registering the same spec is a no-op."""
    return OPERATORS.add(spec, source)


def unregister_operator(name: str) -> None:
    """Remove a runtime-registered operator (entry-point operators come back in a new process)."""
    OPERATORS.remove(name)


def operator_names() -> list[str]:
    """Names of every registered gradient operator."""
    return OPERATORS.names()


def operator_info(name: str) -> OperatorSpec:
    """The declared properties of one operator (an :class:`OperatorSpec`; see ``.adjoint``)."""
    return OPERATORS.get(name)


def operator_source(name: str) -> str:
    return OPERATORS.source(name)
