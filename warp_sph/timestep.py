# NOTE: no `from __future__ import annotations` here: Warp must evaluate kernel annotations.
"""Adaptive time steps chosen on the device: a two-level reduction (no atomics) and a clock update, so
that a step loop needs no host synchronisation.

clock = [t, dt, last dt > 0], counter = [steps taken]. The step is clipped at t_stop (an output time or
t_end); once t reaches t_stop, dt = 0 and a step leaves the state unchanged.
"""

import functools

import warp as wp

from .config import warp_dtype

BLOCK = 256


@functools.cache
def clock_kernels(dtype: str, reduce: str):
    """(partial, choose) kernels. reduce="max": dt = cfl / max_i v_i (v: a rate, e.g. a spectral radius);
    reduce="min": dt = cfl * min_i v_i (v: a per-particle time-step bound)."""
    T = warp_dtype(dtype)
    use_max = reduce == "max"

    @wp.kernel(enable_backward=False, module="unique")
    def partial(values: wp.array(dtype=T), n: int, out: wp.array(dtype=T)):
        b = wp.tid()
        start = b * BLOCK
        end = wp.min(start + BLOCK, n)
        m = T(0.0)
        if wp.static(not use_max):
            m = T(1.0e30)
        for k in range(start, end):
            if wp.static(use_max):
                m = wp.max(m, values[k])
            else:
                m = wp.min(m, values[k])
        out[b] = m

    @wp.kernel(enable_backward=False, module="unique")
    def choose(partials: wp.array(dtype=T), nb: int, cfl: T, dt_max: T, growth: T, t_stop: T,
               clock: wp.array(dtype=T), counter: wp.array(dtype=wp.int32)):
        m = partials[0]
        for b in range(1, nb):
            if wp.static(use_max):
                m = wp.max(m, partials[b])
            else:
                m = wp.min(m, partials[b])
        dt = dt_max
        if wp.static(use_max):
            if m > T(0.0):
                dt = wp.min(cfl / m, dt_max)
        else:
            dt = wp.min(cfl * m, dt_max)
        last = clock[2]
        if growth > T(0.0) and last > T(0.0):
            dt = wp.min(dt, growth * last)
        t = clock[0]
        rem = t_stop - t
        t_new = t + dt
        if dt >= rem:  # clipped: land exactly on t_stop (no float32 creep below it), then zero steps
            dt = wp.max(rem, T(0.0))
            t_new = wp.max(t_stop, t)
        clock[1] = dt
        clock[0] = t_new
        if dt > T(0.0):
            counter[0] = counter[0] + 1
            clock[2] = dt

    return partial, choose


def blocks(n: int) -> int:
    return (n + BLOCK - 1) // BLOCK


@functools.cache
def failure_recorder(dtype: str):
    """wp.func recording, once per particle, the first failing step: its code, time and value (the health
    kernels of every scheme call it; the run loop reads the arrays back)."""
    T = warp_dtype(dtype)

    @wp.func
    def record_failure(i: int, code: int, value: T, clock: wp.array(dtype=T), counter: wp.array(dtype=wp.int32),
                       fail_step: wp.array(dtype=wp.int32), fail_code: wp.array(dtype=wp.int32),
                       fail_time: wp.array(dtype=T), fail_value: wp.array(dtype=T)):
        if code != 0:
            fail_step[i] = counter[0]
            fail_code[i] = code
            fail_time[i] = clock[0]
            fail_value[i] = value

    return record_failure


@functools.cache
def first_failure_kernel():
    """out[b] = the smallest nonzero fail_step of block b (INT32_MAX if none): the run loop reads nb ints per
    chunk instead of the whole per-particle record."""

    @wp.kernel(enable_backward=False, module="unique")
    def first_failure(fail_step: wp.array(dtype=wp.int32), n: int, out: wp.array(dtype=wp.int32)):
        b = wp.tid()
        start = b * BLOCK
        end = wp.min(start + BLOCK, n)
        m = int(2147483647)
        for k in range(start, end):
            s = fail_step[k]
            if s > 0:
                m = wp.min(m, s)
        out[b] = m

    return first_failure
