# NOTE: no `from __future__ import annotations` here: Warp must evaluate kernel annotations.
"""The passes of the shallow-water scheme: the pair-flux loop (through the gather builder) and the element-wise
kernels (ghost particles, derived variables, health).

Weighted particles (Vila): d(w_i U_i)/dt = -w_i sum_j w_j 2 G_ij |A_ij| + w_i S_i, with A_ij the antisymmetric pair
gradient of the `flux` operator (its declared ``flux_pair``, n_ij its sign) and G_ij the form's pair flux.
"""

import functools

import warp as wp

from warp_sph.plugin import (Failure, context_func, correction_columns, failure_recorder, gather_kernel, inputs_for,
                             mirror_matrix, odd_image, operator_info, pair_geometry, particle_inputs_struct,
                             set_correction_columns, warp_types)

from .fluxes import form_func, pair_states_func, state_funcs

#: ghost kinds: mirror images of the particles near a non-periodic end
GHOST_WALL, GHOST_COPY, GHOST_INFLOW, GHOST_OUTFLOW = 0, 1, 2, 3
BOUNDARIES = {"wall": GHOST_WALL, "transmissive": GHOST_COPY, "inflow": GHOST_INFLOW, "outflow": GHOST_OUTFLOW}


@functools.cache
def flux_args(dtype: str):
    T, vec, mat = warp_types(dtype)

    @wp.struct
    class FluxArgs:
        w: wp.array(dtype=T)  # weights (volumes)
        grad_h: wp.array(dtype=vec)  # grad of the smoothing length (operators that need it)
        B: wp.array(dtype=mat)
        q: wp.array(dtype=vec)  # row-sum correction (operators that read it)
        Z: wp.array(dtype=T)  # bed
        depth: wp.array(dtype=T)
        discharge: wp.array(dtype=T)
        slope: wp.array(dtype=vec)  # MUSCL slopes of (H, q) (order 2)
        g: T
        h_dry: T
        d_wh: wp.array(dtype=T)  # d(w h)/dt
        d_wq: wp.array(dtype=T)  # d(w q)/dt
        d_w: wp.array(dtype=T)  # dw/dt (moving particles)
        radius: wp.array(dtype=T)  # spectral radius sum_j 2 w_j |A_ij| lambda_ij
        transport: wp.array(dtype=vec)  # particle velocity v0 (moving particles)

    return FluxArgs


@functools.cache
def flux_ad_args(dtype: str):
    """The arguments of the differentiable pair-flux pass (fixed particles): those of :func:`flux_args` less what
    moving particles need, with g a one-element array (Warp returns no adjoint for a struct's scalar)."""
    T, vec, mat = warp_types(dtype)

    @wp.struct
    class FluxAdArgs:
        w: wp.array(dtype=T)
        grad_h: wp.array(dtype=vec)
        B: wp.array(dtype=mat)
        q: wp.array(dtype=vec)
        Z: wp.array(dtype=T)
        depth: wp.array(dtype=T)
        discharge: wp.array(dtype=T)
        slope: wp.array(dtype=vec)
        g: wp.array(dtype=T)  # one element: an input with an adjoint
        h_dry: T
        d_wh: wp.array(dtype=T)
        d_wq: wp.array(dtype=T)
        radius: wp.array(dtype=T)

    return FluxAdArgs


@functools.cache
def flux_kernel(operator: str, kernel: str, dtype: str, periodic: bool, form: str, flux: str, order: int,
                lagrangian: bool, limiter: str = "minmod", variable: str = "discharge", differentiable: bool = False):
    """Per fluid particle: d(w h)/dt, d(w q)/dt, dw/dt and the spectral radius. Order 2: `limiter` the MUSCL
    limiter (fluxes.LIMITERS), `variable` what is reconstructed beside H (fluxes.RECONSTRUCTED; the slopes are
    those of (H, q) or (H, u) accordingly). `differentiable`: the backward-enabled build of the differentiable run
    (fixed particles only; arguments :func:`flux_ad_args`, g read from a one-element array), the same pair
    arithmetic bit for bit, a module of its own."""
    if differentiable and lagrangian:
        raise ValueError("the differentiable pair-flux pass is written for fixed particles (lagrangian=False)")
    spec = operator_info(operator)
    T, vec, mat = warp_types(dtype)
    inputs = inputs_for(spec, dtype)
    context = context_func(operator, kernel, 1, dtype)
    flux_pair = spec.flux_pair
    minmod, velocity, particle_state = state_funcs(dtype, lagrangian)
    muscl = order == 2
    pair_flux = form_func(form, flux, dtype, lagrangian, variable if muscl else "discharge")
    states = pair_states_func(dtype, order, limiter, variable)
    two = T(2.0)
    Args = flux_ad_args(dtype) if differentiable else flux_args(dtype)

    if differentiable:
        @wp.func
        def gravity(a: Args):
            return a.g[0]
    else:
        @wp.func
        def gravity(a: Args):
            return a.g

    @wp.struct
    class Acc:
        h: T
        q: T
        Z: T
        H: T
        X: T
        u: T
        v0: T
        inputs: particle_inputs_struct(dtype)
        sH: T  # MUSCL slopes of H and q (or u), as scalars (a vec member of the accumulator has no adjoint here)
        sq: T
        am: T
        ap: T
        aw: T
        arho: T

    @wp.func
    def init(a: Args, i: int):
        s = Acc()
        s.h = a.depth[i]
        s.q = a.discharge[i]
        s.Z = a.Z[i]
        H, X, u, v0 = particle_state(s.h, s.q, s.Z, a.h_dry)
        s.H = H
        s.X = X
        s.u = u
        s.v0 = v0
        s.inputs = inputs(a.grad_h, a.B, a.q, i)
        if wp.static(muscl):
            sl = a.slope[i]
            s.sH = sl[0]
            s.sq = sl[1]
        return s

    @wp.func
    def pair(a: Args, p: pair_geometry(dtype), s: Acc):
        # differentiable: the accumulator's sums are linear in g (the loop's adjoint replays each pair), the
        # particle's own state is read only
        j = p.j
        wj = a.w[j]
        g = gravity(a)
        pv = flux_pair(context(p, a.w[p.i], wj, s.inputs, inputs(a.grad_h, a.B, a.q, j)))[0]
        aa = wp.abs(pv)
        n = wp.sign(pv)
        hj = a.depth[j]
        qj = a.discharge[j]
        Zj = a.Z[j]
        Hj, Xj, uj, v0j = particle_state(hj, qj, Zj, a.h_dry)
        # states at the pair interface (MUSCL: H and q, or u, reconstructed at the midpoint between two wet
        # particles, fluxes.interface_func)
        sj = vec()
        if wp.static(muscl):
            sj = a.slope[j]
        HL, HR, bL, bR = states(s.h, s.H, s.q, s.u, s.sH, s.sq, hj, Hj, qj, uj, sj[0], sj[1], -p.x_ij[0], a.h_dry)
        Gh, Gq, lam = pair_flux(HL, HR, bL, bR, s.H, s.X, s.u, s.v0, s.h, s.q, s.Z, Hj, Xj, v0j, Zj, n, g, a.h_dry)
        s.am = s.am - two * wj * aa * Gh
        s.ap = s.ap - two * wj * aa * Gq
        s.arho = s.arho + two * wj * aa * lam
        if wp.static(lagrangian):
            s.aw = s.aw + wj * (v0j - s.v0) * pv
        return s

    @wp.func
    def finish(a: Args, i: int, s: Acc):
        # (wb_x: the source g/2 H_i^2 sum_j w_j 2 X_ij dW_ij is folded into the pairwise pressure term)
        wi = a.w[i]
        a.d_wh[i] = wi * s.am
        a.d_wq[i] = wi * s.ap
        a.radius[i] = s.arho
        if wp.static(not differentiable):
            a.d_w[i] = wi * s.aw
        if wp.static(lagrangian):
            a.transport[i] = vec(s.u, T(0.0), T(0.0))

    name = f"shallow_water_ad_{form}" if differentiable else f"shallow_water_{form}"
    return gather_kernel(name, dtype, (periodic,), False, Args, init, pair, finish, differentiable=differentiable)


@functools.cache
def ghost_mirror_kernel(dtype: str):
    """Ghosts as mirror images of their mothers for what an operator reads besides grad h: the correction matrix
    (1-D: a scalar, unchanged by the mirror), the row-sum correction vector (its x component flips) and, with the
    first-moment correction (with_q = 2: the array holds n vectors q, then the columns of each Q), the matrix
    S Q S, S = diag(-1, 1, 1) (in 1-D Q_xx is unchanged)."""
    T, vec, mat = warp_types(dtype)

    @wp.kernel(enable_backward=False, module="unique")
    def ghost_mirror(nf: int, mother: wp.array(dtype=wp.int32), B: wp.array(dtype=mat), q: wp.array(dtype=vec),
                     with_B: int, with_q: int):
        g = wp.tid()
        m = mother[g]
        if with_B != 0:
            B[nf + g] = B[m]
        if with_q != 0:
            q[nf + g] = odd_image(q[m])
        if with_q == 2:
            n = q.shape[0] // 4
            set_correction_columns(q, n, nf + g, mirror_matrix(correction_columns(q, n, m)))

    return ghost_mirror


@functools.cache
def pack_kernels(dtype: str, differentiable: bool):
    """(pack_Hq, pack_Hu): the fields the MUSCL slopes are taken of, (H, q) or (H, u) (u = 0 where dry), packed
    as the two components of the reconstruction's input; backward-enabled for the differentiable run."""
    T = warp_types(dtype)[0]
    velocity = state_funcs(dtype, False)[1]

    @wp.kernel(enable_backward=differentiable, module="unique")
    def pack_Hq(h: wp.array(dtype=T), q: wp.array(dtype=T), Z: wp.array(dtype=T), out: wp.array2d(dtype=T)):
        i = wp.tid()
        out[i, 0] = h[i] + Z[i]
        out[i, 1] = q[i]

    @wp.kernel(enable_backward=differentiable, module="unique")
    def pack_Hu(h: wp.array(dtype=T), q: wp.array(dtype=T), Z: wp.array(dtype=T), h_dry: T, out: wp.array2d(dtype=T)):
        i = wp.tid()
        out[i, 0] = h[i] + Z[i]
        out[i, 1] = velocity(h[i], q[i], h_dry)

    return pack_Hq, pack_Hu


@functools.cache
def ghost_state_func(dtype: str):
    """(kind, h_m, q_m, value, g) -> (h, q): a ghost's state from its mother's: wall (q -> -q), transmissive,
    inflow (q = value), outflow (h = value while the outflow is subcritical, |u| < sqrt(g h); transmissive once it
    is supercritical). The forward ghosts kernel and the differentiable run's fill share it."""
    T = warp_types(dtype)[0]

    @wp.func
    def ghost_state(c: int, hk: T, qk: T, value: T, grav: T):
        h_out = hk
        q_out = qk
        if c == GHOST_WALL:
            q_out = -qk
        if c == GHOST_INFLOW:
            q_out = value
        if c == GHOST_OUTFLOW:
            if hk <= T(0.0) or qk * qk < grav * hk * hk * hk:
                h_out = value
        return h_out, q_out

    return ghost_state


@functools.cache
def elementwise_kernels(dtype: str):
    """(derive, ghosts, ghost_slopes, ghost_geometry, health, pack_Hq, pack_slope, pack_Hu)."""
    T, vec, mat = warp_types(dtype)
    ghost_state = ghost_state_func(dtype)
    record_failure = failure_recorder(dtype)
    F_DEPTH, F_DISCHARGE = int(Failure.NONFINITE_DEPTH), int(Failure.NONFINITE_DISCHARGE)
    F_NEGATIVE, F_WEIGHT = int(Failure.NEGATIVE_DEPTH), int(Failure.NONPOSITIVE_WEIGHT)

    @wp.kernel(enable_backward=False, module="unique")
    def derive(wh: wp.array(dtype=T), wq: wp.array(dtype=T), w: wp.array(dtype=T), h_dry: T,
               depth: wp.array(dtype=T), discharge: wp.array(dtype=T)):
        # primitive variables from the conserved ones: h = (w h) / w, q = (w q) / w, q = 0 where dry
        i = wp.tid()
        hn = wh[i] / w[i]
        qn = wq[i] / w[i]
        if hn <= h_dry:
            qn = T(0.0)
        depth[i] = hn
        discharge[i] = qn

    @wp.kernel(enable_backward=False, module="unique")
    def ghosts(nf: int, mother: wp.array(dtype=wp.int32), kind: wp.array(dtype=wp.int32),
               mirror: wp.array(dtype=T), value: wp.array(dtype=T), x: wp.array(dtype=vec), Z: wp.array(dtype=T),
               h: wp.array(dtype=T), q: wp.array(dtype=T), w: wp.array(dtype=T), grav: T):
        # ghost g copies its mother: wall (q -> -q), transmissive, inflow (q = value), outflow (h = value
        # while the outflow is subcritical, |u| < sqrt(g h); transmissive once it is supercritical)
        g = wp.tid()
        k = nf + g
        m = mother[g]
        xm = x[m]
        x[k] = vec(T(2.0) * mirror[g] - xm[0], T(0.0), T(0.0))
        w[k] = w[m]
        Z[k] = Z[m]
        hk, qk = ghost_state(kind[g], h[m], q[m], value[g], grav)
        h[k] = hk
        q[k] = qk

    @wp.kernel(enable_backward=False, module="unique")
    def ghost_slopes(nf: int, mother: wp.array(dtype=wp.int32), kind: wp.array(dtype=wp.int32),
                     slope: wp.array(dtype=vec)):
        # MUSCL slopes of the ghosts mirror their mother's: at a wall H is even and q odd about the wall, so
        # dH/dx flips and dq/dx does not (the pair fluxes through the wall then cancel); other ghosts: flat
        g = wp.tid()
        s = slope[mother[g]]
        out = vec()
        if kind[g] == GHOST_WALL:
            out = vec(-s[0], s[1], T(0.0))
        slope[nf + g] = out

    @wp.kernel(enable_backward=False, module="unique")
    def ghost_geometry(nf: int, mother: wp.array(dtype=wp.int32), grad_h: wp.array(dtype=vec),
                       B: wp.array(dtype=mat), with_grad_h: int, with_B: int):
        # ghosts are mirror images: grad h flips, the (1-D, scalar) correction is the mother's. A gather over
        # the ghost's own, truncated neighbourhood would break the mirror symmetry that makes wall fluxes cancel
        g = wp.tid()
        m = mother[g]
        if with_grad_h != 0:
            grad_h[nf + g] = -grad_h[m]
        if with_B != 0:
            B[nf + g] = B[m]

    @wp.kernel(enable_backward=False, module="unique")
    def health(floor: T, h: wp.array(dtype=T), q: wp.array(dtype=T), w: wp.array(dtype=T),
               clock: wp.array(dtype=T), counter: wp.array(dtype=wp.int32), fail_step: wp.array(dtype=wp.int32),
               fail_code: wp.array(dtype=wp.int32), fail_time: wp.array(dtype=T), fail_value: wp.array(dtype=T)):
        # after every step: non-finite depth or discharge, a depth below the floor (the run's fail_depth_below:
        # 0, a negative depth, by default), non-positive weight
        i = wp.tid()
        if fail_step[i] == 0:
            code = int(0)
            v = h[i]
            if not wp.isfinite(h[i]):
                code = F_DEPTH
            elif not wp.isfinite(q[i]):
                code = F_DISCHARGE
                v = q[i]
            elif h[i] < floor:
                code = F_NEGATIVE
            elif w[i] <= T(0.0):
                code = F_WEIGHT
                v = w[i]
            record_failure(i, code, v, clock, counter, fail_step, fail_code, fail_time, fail_value)

    pack_Hq, pack_Hu = pack_kernels(dtype, False)

    @wp.kernel(enable_backward=False, module="unique")
    def pack_slope(s2: wp.array2d(dtype=vec), out: wp.array(dtype=vec)):
        i = wp.tid()
        out[i] = vec(s2[i, 0][0], s2[i, 1][0], T(0.0))

    return derive, ghosts, ghost_slopes, ghost_geometry, health, pack_Hq, pack_slope, pack_Hu
