# NOTE: no `from __future__ import annotations` here: Warp must evaluate kernel annotations.
"""The operator passes: gradients through a plugin's pair term, correction matrices, flux pairs.

One kernel per (operator, smoothing kernel, dimension, periodic axes, dtype, options), memoised; every pass is a
call to the gather builder (:mod:`warp_sph.neighbours.gather`), so this module holds only the physics of each
pass. Backward passes are off unless ``differentiable=True``."""

import functools

import warp as wp

from ..base.types import warp_types
from ..neighbours.gather import gather_kernel, pair_geometry
from .context import context_func, inputs_for, pair_gradient_func, particle_inputs_func, particle_inputs_struct
from .spec import operator_info


@functools.cache
def unit_rows(K: int, dtype: str) -> tuple:
    """The K unit vectors of length K (constants of the backward variants: row k of a (K, 3) accumulator)."""
    T = warp_types(dtype)[0]
    V = wp.types.vector(K, T)
    return tuple(V(*[T(1.0) if m == k else T(0.0) for m in range(K)]) for k in range(K))


@functools.cache
def gradient_args(dtype: str):
    """The arrays of a gradient pass: weights w, grad h (read only if the grad h term is compiled), correction
    matrices B and row-sum corrections q (read only if the operator needs them), field values f (N, k) and the
    output (N, k) of vec3."""
    T, vec, mat = warp_types(dtype)

    @wp.struct
    class GradientArgs:
        w: wp.array(dtype=T)
        grad_h: wp.array(dtype=vec)
        B: wp.array(dtype=mat)
        q: wp.array(dtype=vec)
        f: wp.array2d(dtype=T)
        out: wp.array2d(dtype=vec)

    return GradientArgs


@functools.cache
def gradient_kernel(operator: str, kernel: str, dim: int, periodic: tuple, dtype: str, components: int = 1,
                    with_grad_h: bool = True, differentiable: bool = False, ordered: bool = False):
    """The gather pass of one operator: out[i, c] = sum_j w_j pair(f[i,c], f[j,c], p) (see :func:`gradient_args`)."""
    spec = operator_info(operator)
    T, vec, mat = warp_types(dtype)
    context = context_func(operator, kernel, dim, dtype, with_grad_h)
    inputs = inputs_for(spec, dtype, with_grad_h)
    opair = spec.pair
    K = int(components)
    Args = gradient_args(dtype)

    @wp.struct
    class Acc:
        s: wp.types.matrix((K, 3), T)
        inputs: particle_inputs_struct(dtype)

    @wp.func
    def init(a: Args, i: int):
        acc = Acc()
        acc.inputs = inputs(a.grad_h, a.B, a.q, i)
        return acc

    @wp.func
    def pair(a: Args, p: pair_geometry(dtype), acc: Acc):
        wj = a.w[p.j]
        c = context(p, a.w[p.i], wj, acc.inputs, inputs(a.grad_h, a.B, a.q, p.j))
        for k in range(wp.static(K)):
            acc.s[k] = acc.s[k] + wj * opair(a.f[p.i, k], a.f[p.j, k], c)
        return acc

    if differentiable:
        # Warp's adjoint drops a store into a row of a struct's matrix field (acc.s[k] = ...): the backward variant
        # adds the whole (K, 3) matrix instead, which is the same sum (the other rows get exact zeros).
        # The forward variant above is left as it was (same source, same module hash, same cache entry).
        rows = unit_rows(K, dtype)

        @wp.func
        def pair_ad(a: Args, p: pair_geometry(dtype), acc: Acc):
            wj = a.w[p.j]
            c = context(p, a.w[p.i], wj, acc.inputs, inputs(a.grad_h, a.B, a.q, p.j))
            for k in range(wp.static(K)):
                acc.s = acc.s + wp.outer(wp.static(rows[k]), wj * opair(a.f[p.i, k], a.f[p.j, k], c))
            return acc

        pair = pair_ad

    @wp.func
    def finish(a: Args, i: int, acc: Acc):
        for k in range(wp.static(K)):
            a.out[i, k] = acc.s[k]

    return gather_kernel(f"gradient_{operator}", dtype, periodic, ordered, Args, init, pair, finish,
                         differentiable=differentiable)


@functools.cache
def correction_args(dtype: str):
    """The Warp struct of :func:`correction_kernel`'s arguments in `dtype` (one class per dtype, cached):
    volumes ``w``, ``grad_h``, the fallback thresholds ``det_min``, ``cond_max``, ``lam_min`` and the outputs
    ``B`` (the correction matrices) and ``flag`` (0, or the fallback that applied: 1 singular or ill-conditioned,
    2 truncated support)."""
    T, vec, mat = warp_types(dtype)

    @wp.struct
    class CorrectionArgs:
        w: wp.array(dtype=T)
        grad_h: wp.array(dtype=vec)
        det_min: T
        cond_max: T
        lam_min: T  # surface fallback (correction_kernel(..., surface=True)): B_i = I where lambda_min(M_i) < lam_min
        B: wp.array(dtype=mat)
        flag: wp.array(dtype=wp.int32)

    return CorrectionArgs


#: correction flags: the matrix was inverted, fell back to the identity (ill-conditioned), or to the identity
#: because the particle's support is truncated (a free surface, surface=True)
CORRECTED, FALLBACK_ILL_CONDITIONED, FALLBACK_SURFACE = 0, 1, 2


@functools.cache
def correction_ad_args(dtype: str):
    """The arrays of the backward variant of the correction pass: those of :func:`correction_args` and the
    distance of each particle to the nearest switch of the fallback (``margin``)."""
    T, vec, mat = warp_types(dtype)

    @wp.struct
    class CorrectionADArgs:
        w: wp.array(dtype=T)
        grad_h: wp.array(dtype=vec)
        det_min: T
        cond_max: T
        lam_min: T
        B: wp.array(dtype=mat)
        flag: wp.array(dtype=wp.int32)
        margin: wp.array(dtype=T)  # min over the switches of |value / threshold - 1| (det, cond, lambda_min)

    return CorrectionADArgs


@functools.cache
def correction_kernel(kernel: str, dim: int, periodic: tuple, dtype: str, form: str = "mean_h",
                      with_grad_h: bool = False, ordered: bool = False, surface: bool = False,
                      differentiable: bool = False):
    """B_i = [sum_j w_j g_ij (x) (x_j - x_i)]^-1 (gradient as the first factor), with the identity as the
    fallback where ``|det M| <= det_min`` or the Frobenius condition number exceeds cond_max (flag 1). With surface,
    also where the smallest eigenvalue of the symmetric part of M falls below lam_min (flag 2): Marrone et al.
    (2010)'s free-surface indicator, about 1 inside the fluid, 0.5 on a flat surface, lower at corners; a
    renormalised gradient over a truncated support is consistent but has no pressure condition behind it, and
    is what makes renormalised pairs blow up at an impact (docs/validation.md). Unused axes (d < 3) get
    M_aa = 1 by adding the identity there (the sums in M_aa are exact zeros for a set in fewer dimensions).

    differentiable: the backward-enabled build (args :func:`correction_ad_args`, same B and flags). B = M^-1 is
    differentiated through; the fallback to the identity is a switch (``|det M|`` against det_min, the condition
    number against cond_max, lambda_min(sym M) against lam_min): piecewise, B = I has zero derivative, and at
    the switch itself there is none: ``margin`` says how close each particle is to one (callers refuse a margin
    below their tolerance)."""
    T, vec, mat = warp_types(dtype)
    pg = pair_gradient_func(kernel, dim, dtype, form, with_grad_h, False)
    inputs = particle_inputs_func(dtype, with_grad_h, False)  # B is this pass's output: never read
    Args = correction_ad_args(dtype) if differentiable else correction_args(dtype)
    pad = mat(*[T(1.0) if (r == c and r >= dim) else T(0.0) for r in range(3) for c in range(3)])
    big = T(1.0e300) if dtype == "float64" else T(1.0e30)

    @wp.struct
    class Acc:
        M: mat
        gh: vec

    @wp.func
    def init(a: Args, i: int):
        acc = Acc()
        acc.gh = inputs(a.grad_h, a.B, a.grad_h, i).gh
        return acc

    @wp.func
    def pair(a: Args, p: pair_geometry(dtype), acc: Acc):
        gi, gj = pg(p.x_ij, p.r, p.h_i, p.h_j, acc.gh, inputs(a.grad_h, a.B, a.grad_h, p.j).gh)
        acc.M = acc.M + a.w[p.j] * wp.outer(gi, -p.x_ij)
        return acc

    @wp.func
    def finish(a: Args, i: int, acc: Acc):
        M = acc.M + pad
        det = wp.determinant(M)
        flag = int(FALLBACK_ILL_CONDITIONED)
        Binv = wp.identity(n=3, dtype=T)
        margin = T(0.0)
        if wp.static(differentiable):
            margin = wp.abs(wp.abs(det) / a.det_min - T(1.0))
        if wp.abs(det) > a.det_min:
            Minv = wp.inverse(M)
            cond = wp.sqrt(wp.ddot(M, M) * wp.ddot(Minv, Minv))
            if wp.static(differentiable):
                margin = wp.min(margin, wp.abs(cond / a.cond_max - T(1.0)))
            if cond < a.cond_max:
                Binv = Minv
                flag = CORRECTED
        if wp.static(surface):
            Q, lam = wp.eig3(T(0.5) * (M + wp.transpose(M)))
            lmin = wp.min(lam)
            if wp.static(differentiable):
                if a.lam_min > T(0.0):
                    margin = wp.min(margin, wp.abs(lmin / a.lam_min - T(1.0)))
            if lmin < a.lam_min:
                Binv = wp.identity(n=3, dtype=T)
                flag = FALLBACK_SURFACE
        a.B[i] = Binv
        a.flag[i] = flag
        if wp.static(differentiable):
            a.margin[i] = wp.min(margin, big)

    name = ("correction_ad_" if differentiable else "correction_") + form + ("_surface" if surface else "")
    return gather_kernel(name, dtype, periodic, ordered, Args, init, pair, finish, differentiable=differentiable)


@functools.cache
def flux_pair_kernel(operator: str, kernel: str, dim: int, periodic: tuple, dtype: str, ordered: bool = False):
    """The antisymmetric pair gradient A_ij of a conservative operator for every pair: out[offset[i] + k] = A_ij and
    partner[offset[i] + k] = j for the k-th interacting neighbour of i (candidate order, as the pair list)."""
    spec = operator_info(operator)
    T, vec, mat = warp_types(dtype)
    context = context_func(operator, kernel, dim, dtype, True)
    inputs = inputs_for(spec, dtype)
    flux = spec.flux_pair

    @wp.struct
    class Args:
        w: wp.array(dtype=T)
        grad_h: wp.array(dtype=vec)
        B: wp.array(dtype=mat)
        q: wp.array(dtype=vec)
        offset: wp.array(dtype=wp.int32)
        partner: wp.array(dtype=wp.int32)
        out: wp.array(dtype=vec)

    @wp.struct
    class Acc:
        k: int
        inputs: particle_inputs_struct(dtype)

    @wp.func
    def init(a: Args, i: int):
        acc = Acc()
        acc.k = a.offset[i]
        acc.inputs = inputs(a.grad_h, a.B, a.q, i)
        return acc

    @wp.func
    def pair(a: Args, p: pair_geometry(dtype), acc: Acc):
        c = context(p, a.w[p.i], a.w[p.j], acc.inputs, inputs(a.grad_h, a.B, a.q, p.j))
        a.out[acc.k] = flux(c)
        a.partner[acc.k] = p.j
        acc.k = acc.k + 1
        return acc

    @wp.func
    def finish(a: Args, i: int, acc: Acc):
        pass

    return gather_kernel(f"flux_pair_{operator}", dtype, periodic, ordered, Args, init, pair, finish), Args
