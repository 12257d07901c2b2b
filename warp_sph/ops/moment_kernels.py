# NOTE: no `from __future__ import annotations` here: Warp must evaluate kernel annotations.
"""The first-moment solve's own kernels (stage 1 of the first-moment correction, :mod:`.rowsum`): rows and moments
in regularised least squares over 4 vectors per particle (q and the three columns of Q) — its regularisation and
its matrix-vector product; its system is the row-sum system kernel with ``moments=True`` (:mod:`.rowsum_kernels`).

The product is a kernel apart from the row-sum one: it carries the Q unknowns and their mirror images, which the
row sums' product (one vector per particle) has no use for."""

import functools

import warp as wp

from ..base.errors import InputError
from ..base.types import warp_types
from ..kernels import kernel_functions
from ..neighbours.gather import gather_kernel, pair_geometry
from .context import correction_columns, mirror_matrix, odd_image
from .spec import OPERATORS, operator_info


def moment_regularisation(mu) -> float:
    """The first-moment correction's regularisation, checked: a positive number (InputError otherwise)."""
    if not float(mu) > 0.0:
        raise InputError(f"moment_mu must be positive (got {mu!r}): it regularises the first-moment correction "
                         f"(consistent_linear), whose exact system is singular and, on irregular sets, infeasible; "
                         f"the default is 1e-2")
    return float(mu)


def refuse_undifferentiable(*names) -> None:
    """InputError naming the first gradient operator among `names` (others, e.g. Laplacians, are skipped) that has
    no adjoint: the first-moment correction's two regularised stages have none here."""
    for name in names:
        if name in OPERATORS and not operator_info(name).differentiable:
            raise InputError(f"{name}: differentiation through the first-moment correction is not implemented (the "
                             f"adjoint of its moment solve is not written); differentiate lacome_consistent instead "
                             f"(in a scheme, in its slot: operators={{slot: 'lacome_consistent'}}), or run {name} "
                             f"without gradients")


@functools.cache
def moment_matvec_args(dtype: str):
    T, vec, _ = warp_types(dtype)

    @wp.struct
    class MomentMatvecArgs:
        w: wp.array(dtype=T)
        mask: wp.array(dtype=wp.int32)
        x: wp.array(dtype=vec)  # 4 n
        out: wp.array(dtype=vec)  # 4 n
        diag: wp.array(dtype=T)  # (1 + mu) D
        mu_frac: T  # mu / (1 + mu): the regularisation term is mu_frac diag x
        n: int
        rows: int
        mother: wp.array(dtype=wp.int32)
        reflect: int

    return MomentMatvecArgs


@functools.cache
def moment_matvec_kernel(kernel: str, dim: int, periodic: tuple, dtype: str, ordered: bool):
    """out = (K + mu D) x over the (q, Q) unknowns: with dA_ij = psi_ij [x_i - x_j + (X_i + X_j) x_ji], the rows
    w_i sum_j w_j dA_ij and the moments w_i sum_j w_j dA_ij x_ji^T (column by column) on solved rows, x on free
    rows. Free neighbours' unknowns are 0; a ghost j >= rows with reflect takes its mother's, mirrored (q: first
    component flipped; Q: S Q S with S = diag(-1, 1, 1)), as the row-sum matvec does."""
    T, vec, mat = warp_types(dtype)
    kf = kernel_functions(kernel, dim, dtype)
    Args = moment_matvec_args(dtype)

    @wp.struct
    class Acc:
        xi: vec
        Xi: mat
        s: vec
        M: mat

    @wp.func
    def init(a: Args, i: int):
        s = Acc()
        s.xi = a.x[i]
        s.Xi = correction_columns(a.x, a.n, i)
        return s

    @wp.func
    def pair(a: Args, p: pair_geometry(dtype), s: Acc):
        psi = -kf.dWdr(p.r, wp.max(p.h_i, p.h_j))
        xj = vec()
        Xj = mat()
        if p.j >= a.rows:
            if a.reflect != 0:
                m = a.mother[p.j - a.rows]
                if a.mask[m] != 0:
                    xj = odd_image(a.x[m])
                    Xj = mirror_matrix(correction_columns(a.x, a.n, m))
        elif a.mask[p.j] != 0:
            xj = a.x[p.j]
            Xj = correction_columns(a.x, a.n, p.j)
        xji = -p.x_ij
        dA = psi * (s.xi - xj + (s.Xi + Xj) * xji)
        wj = a.w[p.j]
        s.s = s.s + wj * dA
        s.M = s.M + wj * wp.outer(dA, xji)
        return s

    @wp.func
    def finish(a: Args, i: int, s: Acc):
        if a.mask[i] != 0:
            wi = a.w[i]
            a.out[i] = wi * s.s + (a.mu_frac * a.diag[i]) * s.xi
            R = wp.transpose(s.M)
            for c in range(3):
                a.out[(c + 1) * a.n + i] = wi * R[c] + (a.mu_frac * a.diag[(c + 1) * a.n + i]) * a.x[(c + 1) * a.n + i]
        else:
            a.out[i] = s.xi
            for c in range(3):
                a.out[(c + 1) * a.n + i] = a.x[(c + 1) * a.n + i]

    return gather_kernel("moment_matvec", dtype, periodic, ordered, Args, init, pair, finish)
