"""The two operator contracts and their registries: gradient operators (:class:`OperatorSpec`) and
Laplacians (:class:`LaplacianSpec`).

A gradient operator is a ``wp.func`` pair term ``pair(f_i, f_j, p)`` of the field values and the pair context
``p`` (a struct the factory fills: x_ij, r, h_i, h_j, w_i, w_j, g_ij, g_ji, B_i, B_j, W_ij; see
:func:`warp_sph.ops.context.pair_context`), the properties the operator guarantees, and its adjoint partner.
What the pair term needs beyond the geometry (the reverse gradient g_ji, the correction matrices, the kernel
value, the own weight, the row-sum and first-moment corrections) is read off the attributes its source uses, so a
plugin cannot forget to ask for it; a declared need that contradicts the source is refused.

A Laplacian is a symmetric pair weight ``pair(q) -> lambda_ij >= 0`` of the pair geometry (docs/theory.md §2.8),
optionally normalised by the particle moments (:mod:`warp_sph.ops.moments`).

Both register through entry-point groups (``warp_sph.operators``, ``warp_sph.laplacians``), built-ins included."""

from __future__ import annotations

import ast
import inspect
import textwrap
from dataclasses import dataclass, field, fields

from ..base.errors import InputError
from ..base.registry import Registry

#: How the per-pair kernel gradient g_ij is formed (the factory owns both forms):
#:   "mean_h": grad W(x_ij, h_ij) with h_ij = (h_i + h_j)/2, so g_ji = -g_ij;
#:   "own_h":  the Lacome strong kernel xi^s_ij = dW/dr(r_ij, h_i) e_ij [+ dW/dh(r_ij, h_i) grad h_i],
#:             and g_ji = xi^s_ji with h_j, grad h_j (docs/theory.md §2.5).
PAIR_GRADIENTS = ("mean_h", "own_h")

#: How the first-moment correction is solved (:class:`~warp_sph.plugin.RowSumSolver`): in regularised least
#: squares, or exactly (to the solver's moment tolerance) on every row it solves
MOMENT_SOLVES = ("regularised", "exact")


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
    particle's neighbours (a row-sum solve, :class:`~warp_sph.plugin.RowSumSolver`); it must declare that
    flux_pair. One that also reads the per-particle matrices Q_i, Q_j (needs_moments) has them solved for first,
    so that its first moments sum_j w_j A_ij (x_j - x_i)^T come to the identity (the first-moment correction):
    ``moment_solve="regularised"`` in regularised least squares (cheap, not exact: consistent_linear),
    ``"exact"`` to the solver's moment tolerance on every row it solves (sphinx: exact for linear fields there).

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
    moment_solve: str = "regularised"  # with the first-moment correction: "regularised" or "exact"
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
        if self.moment_solve not in MOMENT_SOLVES:
            raise InputError(f"operator {self.name!r}: moment_solve must be one of {MOMENT_SOLVES}")
        if self.moment_solve == "exact" and not self.needs_moments:
            raise InputError(f"operator {self.name!r}: moment_solve='exact' needs the first-moment correction, but "
                             f"its pair term does not read p.Q_i / p.Q_j")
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
                "needs_row_sum", "needs_moments", "moment_solve", "pair_gradient", "closed_sets_only")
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


#: the fields of the pair geometry a Laplacian's pair weight may read
LAPLACIAN_FIELDS = ("x_ij", "r", "r2", "h_ij", "dWdr_r")


#: how a normalised Laplacian's weight is corrected per particle (module docstring, docs/theory.md §2.8)
NORMALISATIONS = {
    "trace": "lambda_ij 2 / (n_i + n_j), n_i = sum_j w_j lambda_ij r_ij^2 / (2 d)",
    "tensor": "lambda_ij e^T (A_i + A_j)/2 e, "
              "sum_j w_j lambda_ij r^2 (e^T A_i e)(e^T H e)/2 = tr H for all symmetric H",
    "consistent": "lambda_ij (e^T A_i e + b_i . e_ji), sum_j w_j lambda~_ij x_ji = 0, "
                  "sum_j w_j lambda~_ij x_ji x_ji^T / 2 = I",
}


#: the "tensor" normalisation falls back to the trace one where lambda_min(A_i) n_i is below this (A_i = I / n_i on a
#: lattice-symmetric support, so this is the smallest eigenvalue relative to the isotropic one)
TENSOR_MIN_EIGENVALUE = 0.25


@dataclass(frozen=True)
class LaplacianSpec:
    """A Laplacian operator: its pair weight and what it guarantees.

    ``pair`` is a ``wp.func`` (q) -> scalar, the weight lambda_ij >= 0 of L(f)_i = sum_j w_j lambda_ij (f_j - f_i);
    it must be symmetric in i, j when ``symmetric`` is declared (verify checks it). ``normalised``: the factory
    corrects lambda_ij by the particle moments, as ``normalisation`` says (``NORMALISATIONS``; "trace": divides
    it by (n_i + n_j)/2). ``exact_quadratic_lattice``: L(x_a^2) = 2 on a lattice with a full support (the property
    that removes the fixed-h/dx bias); ``exact_quadratic``: L(q) = tr Hess q for every quadratic q on any set where
    the moment system is well-posed (only the row-wise "consistent" normalisation can: a symmetric scalar pair weight
    cannot impose the second-moment tensor row by row)."""

    name: str
    pair: object
    summary: str
    formula: str
    symmetric: bool
    exact_quadratic_lattice: bool
    normalised: bool = False
    reference: str = ""
    extra: dict = field(default_factory=dict, compare=False)
    normalisation: str = "trace"
    exact_quadratic: bool = False

    def __post_init__(self):
        if not self.name or not self.name.replace("_", "").isalnum():
            raise InputError(f"laplacian name {self.name!r} must be a non-empty identifier")
        if self.normalisation not in NORMALISATIONS:
            raise InputError(f"laplacian {self.name!r}: normalisation {self.normalisation!r} is not one of "
                             f"{', '.join(NORMALISATIONS)}")
        if self.normalisation != "trace" and not self.normalised:
            raise InputError(f"laplacian {self.name!r}: normalisation {self.normalisation!r} needs normalised=True")
        if self.symmetric and self.normalised and self.normalisation == "consistent":
            raise InputError(f"laplacian {self.name!r}: the consistent normalisation is row-wise (not symmetric)")
        reads = context_reads(self.pair, 0)
        if reads is not None:
            unknown = sorted(reads - set(LAPLACIAN_FIELDS))
            if unknown:
                raise InputError(f"laplacian {self.name!r}: its pair weight reads "
                                 f"{', '.join('q.' + u for u in unknown)}, which the pair geometry does not have "
                                 f"(fields: {', '.join(LAPLACIAN_FIELDS)})")

    @property
    def tensor(self) -> bool:
        """Whether its particle moments are a :func:`~warp_sph.plugin.tensor_moment` record (else one scalar n_i)."""
        return self.normalised and self.normalisation != "trace"

    def properties(self) -> dict:
        """The declared properties as a plain dict (for tables and JSON)."""
        return {"symmetric": self.symmetric, "conservative": self.symmetric,
                "exact_quadratic_lattice": self.exact_quadratic_lattice, "exact_quadratic": self.exact_quadratic,
                "normalised": self.normalised, "normalisation": self.normalisation if self.normalised else None}


LAPLACIANS = Registry("laplacian", "warp_sph.laplacians", LaplacianSpec)


def register_laplacian(spec: LaplacianSpec, source: str = "runtime") -> LaplacianSpec:
    """Register a Laplacian (what an entry point of ``warp_sph.laplacians`` does on load).

    Args:
        spec: the Laplacian's declaration.
        source: where it comes from ("runtime", "built-in", an entry point), named when another
            registration of the same name is refused.

    Returns:
        `spec`. Re-registering the same object is a no-op.

    Raises:
        InputError: `spec` is not a :class:`LaplacianSpec`, or another Laplacian has its name.
    """
    return LAPLACIANS.add(spec, source)


def laplacian_names() -> list:
    """Names of every registered Laplacian."""
    return LAPLACIANS.names()


def laplacian_info(name: str) -> LaplacianSpec:
    """The declaration of one registered Laplacian (its pair weight, symmetry and normalisation).

    Raises:
        InputError: no Laplacian has that name (the message suggests the closest registered ones).
    """
    return LAPLACIANS.get(name)


def require_flux_pair(name: str, scheme: str, conserved: str = "mass",
                      alternatives: str = "'conservative', 'renormalised_conservative' or 'lacome'") -> OperatorSpec:
    """The flux operator of a flux-form scheme (its pair fluxes F_ij = -F_ji): an operator that declares an
    antisymmetric pair gradient A_ij (``flux_pair``), else a refusal naming the operator's adjoint where that one
    declares it, or the alternatives."""
    spec = operator_info(name)
    if spec.flux_pair is None:
        hint = f"; use its adjoint {spec.adjoint!r}" if spec.adjoint and operator_info(spec.adjoint).flux_pair \
            else f"; use {alternatives}"
        raise InputError(
            f"operator {spec.name!r} cannot serve as the flux operator of the {scheme} scheme: it is not "
            f"conservative and declares no antisymmetric pair gradient A_ij, so the pair fluxes would not cancel "
            f"and {conserved} would not be conserved{hint}")
    return spec
