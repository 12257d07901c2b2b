# NOTE: no `from __future__ import annotations` here: Warp must evaluate kernel annotations.
"""The pair context operators read, and the per-particle inputs the factory fills it from.

:func:`pair_context` is the struct a plugin's pair term receives; :func:`context_func` fills it for one pair with
only what the plugin's source reads (the grad h term, the correction matrix, the reverse pair gradient, the kernel
value and the minimum image of each periodic axis are compiled in only where they are read:
``wp.static`` gates). :func:`pair_gradient_func` forms the pair kernel gradient (mean-h or the Lacome own-h form)."""

import functools
from typing import Any

import warp as wp

from ..base.types import warp_types
from ..kernels import kernel_functions
from ..neighbours.gather import pair_geometry
from .spec import operator_info


@functools.cache
def pair_context(dtype: str):
    """The struct an operator's pair term reads (``p`` in ``pair(f_i, f_j, p)``). Always filled: x_ij = x_i - x_j
    (minimum image), r, h_i, h_j, w_j and g_ij (the pair kernel gradient seen from i, pointing from i to j). Filled
    where the pair term reads them: g_ji (seen from j), B_i, B_j (correction matrices), W_ij = W(r, h_ij), w_i, and
    the row-sum correction q_i, q_j with its symmetric pair weight psi_ij = |dW/dr(r, max(h_i, h_j))| (the support of
    the pair relation) (see
    :mod:`warp_sph.rowsum`: q makes sum_j w_j flux_pair(p) vanish at every particle), and the first-moment
    correction matrices Q_i, Q_j (which bring sum_j w_j flux_pair(p) (x_j - x_i)^T to the identity)."""
    T, vec, mat = warp_types(dtype)

    @wp.struct
    class PairContext:
        x_ij: vec
        r: T
        h_i: T
        h_j: T
        w_i: T
        w_j: T
        g_ij: vec
        g_ji: vec
        B_i: mat
        B_j: mat
        W_ij: T
        q_i: vec
        q_j: vec
        psi_ij: T
        Q_i: mat
        Q_j: mat

    return PairContext


@functools.cache
def pair_gradient_func(kernel: str, dim: int, dtype: str, form: str, with_grad_h: bool, reverse: bool):
    """(x_ij, r, h_i, h_j, grad h_i, grad h_j) -> (g_ij, g_ji): the per-pair kernel gradients.

    form "mean_h": g_ij = dW/dr(r, h_ij) x_ij / r with h_ij = (h_i + h_j)/2, and g_ji = -g_ij.

    form "own_h": g_ij = xi^s_ij = dW/dr(r, h_i) e_ij [+ dW/dh(r, h_i) grad h_i]; g_ji = xi^s_ji (computed only if
    `reverse`)."""
    T, vec, _ = warp_types(dtype)
    kf = kernel_functions(kernel, dim, dtype)
    half = T(0.5)

    if form == "mean_h":

        @wp.func
        def pair_gradients(xij: vec, r: T, hi: T, hj: T, ghi: vec, ghj: vec):
            g = kf.dWdr_r(r, half * (hi + hj)) * xij
            return g, -g

        return pair_gradients

    @wp.func
    def strong_gradient(xij: vec, r: T, h: T, gh: vec):
        # xi^s for the pair seen from the particle that owns (h, grad h); xij points away from it
        g = kf.dWdr_r(r, h) * xij
        if wp.static(with_grad_h):
            g = g + kf.dWdh(r, h) * gh
        return g

    @wp.func
    def pair_gradients(xij: vec, r: T, hi: T, hj: T, ghi: vec, ghj: vec):
        gi = strong_gradient(xij, r, hi, ghi)
        gj = vec()
        if wp.static(reverse):
            gj = strong_gradient(-xij, r, hj, ghj)
        return gi, gj

    return pair_gradients


@functools.cache
def particle_inputs_struct(dtype: str):
    """What an operator needs of a particle besides its field values: grad h and the correction matrix B."""
    T, vec, mat = warp_types(dtype)

    @wp.struct
    class ParticleInputs:
        gh: vec
        B: mat
        q: vec
        Q: mat

    return ParticleInputs


@wp.func
def correction_columns(q: wp.array(dtype=Any), n: int, k: int):
    """Q_k of a first-moment correction array (n vectors q, then the columns of the Q: column c of Q_k at
    q[(c + 1) n + k])."""
    return wp.matrix_from_cols(q[n + k], q[2 * n + k], q[3 * n + k])


@wp.func
def set_correction_columns(q: wp.array(dtype=Any), n: int, k: int, Q: Any):
    """Store Q as Q_k of a first-moment correction array (the inverse of correction_columns)."""
    Qt = wp.transpose(Q)
    q[n + k] = Qt[0]
    q[2 * n + k] = Qt[1]
    q[3 * n + k] = Qt[2]


@wp.func
def odd_image(v: Any):
    """A correction vector's mirror image across a wall normal to x (a ghost's q): its x component flipped."""
    return type(v)(-v[0], v[1], v[2])


@wp.func
def mirror_matrix(Q: Any):
    """S Q S, S = diag(-1, 1, 1): a first-moment matrix's mirror image across a wall normal to x (a ghost's Q)."""
    Qt = wp.transpose(Q)
    return wp.matrix_from_cols(-odd_image(Qt[0]), odd_image(Qt[1]), odd_image(Qt[2]))


@functools.cache
def particle_inputs_func(dtype: str, with_grad_h: bool, needs_B: bool, needs_q: bool = False,
                         needs_Q: bool = False):
    """(grad_h, B, q, k) -> ParticleInputs of particle k (grad h, correction matrix, row-sum correction vector and
    first-moment matrix): the zero vector and the identity where the variant does not use them (nothing is read
    then). With the first-moment correction the q array holds n vectors q_k and then the columns of the Q_k,
    column c of Q_k at q[(c + 1) n + k]."""
    T, vec, mat = warp_types(dtype)
    PI = particle_inputs_struct(dtype)

    @wp.func
    def particle_inputs(grad_h: wp.array(dtype=vec), B: wp.array(dtype=mat), q: wp.array(dtype=vec), k: int):
        s = PI()
        s.B = wp.identity(n=3, dtype=T)
        if wp.static(with_grad_h):
            s.gh = grad_h[k]
        if wp.static(needs_B):
            s.B = B[k]
        if wp.static(needs_q):
            s.q = q[k]
        if wp.static(needs_Q):
            s.Q = correction_columns(q, q.shape[0] // 4, k)
        return s

    return particle_inputs


def inputs_for(spec, dtype: str, with_grad_h: bool = True):
    """The particle_inputs func of one operator (what its pair terms read of each particle)."""
    return particle_inputs_func(dtype, bool(spec.needs_grad_h and with_grad_h), spec.needs_correction,
                                spec.needs_row_sum, spec.needs_moments)


@functools.cache
def context_func(operator: str, kernel: str, dim: int, dtype: str, with_grad_h: bool = True):
    """(pair, w_i, w_j, inputs_i, inputs_j) -> the PairContext of one operator: the geometry, g_ij and whatever
    else its pair terms read (declared requirements are derived from the plugin's source); inputs are the
    ParticleInputs (grad h, B) of i and j."""
    spec = operator_info(operator)
    T, vec, mat = warp_types(dtype)
    PC = pair_context(dtype)
    Pair = pair_geometry(dtype)
    PI = particle_inputs_struct(dtype)
    gh_term = bool(spec.needs_grad_h and with_grad_h)
    pg = pair_gradient_func(kernel, dim, dtype, spec.pair_gradient, gh_term, spec.needs_reverse)
    kf = kernel_functions(kernel, dim, dtype)
    reads = spec.reads
    rev, corr, kval, ownw = spec.needs_reverse, spec.needs_correction, "W_ij" in reads, "w_i" in reads
    rowsum, moments = spec.needs_row_sum, spec.needs_moments

    @wp.func
    def context(p: Pair, wi: T, wj: T, ini: PI, inj: PI):
        c = PC()
        gi, gj = pg(p.x_ij, p.r, p.h_i, p.h_j, ini.gh, inj.gh)
        c.x_ij = p.x_ij
        c.r = p.r
        c.h_i = p.h_i
        c.h_j = p.h_j
        c.w_j = wj
        c.g_ij = gi
        if wp.static(rev):
            c.g_ji = gj
        if wp.static(corr):
            c.B_i = ini.B
            c.B_j = inj.B
        if wp.static(kval):
            c.W_ij = kf.W(p.r, T(0.5) * (p.h_i + p.h_j))
        if wp.static(ownw):
            c.w_i = wi
        if wp.static(rowsum):
            c.q_i = ini.q
            c.q_j = inj.q
            c.psi_ij = -kf.dWdr(p.r, wp.max(p.h_i, p.h_j))
        if wp.static(moments):
            c.Q_i = ini.Q
            c.Q_j = inj.Q
        return c

    return context
