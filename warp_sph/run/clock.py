# NOTE: no `from __future__ import annotations` here: Warp must evaluate kernel annotations.
"""The device clock every scheme shares, so that a step loop needs no host synchronisation.

:class:`DeviceClock` holds clock = [t, dt, last dt > 0] and counter = [steps taken] on the device and chooses dt
there from a per-particle bound (a two-level reduction, no atomics); the step is clipped at ``t_stop`` (an output
time or t_end), and once t reaches it, dt = 0 and a step leaves the state unchanged."""

import functools

import warp as wp

from ..base.config import warp_dtype
from ..base.failures import BLOCK, blocks


@functools.cache
def clock_kernels(dtype: str, reduce: str):
    """(partial, choose) kernels. reduce="max": dt = cfl / max_i v_i (v: a rate, e.g. a spectral radius);
    reduce="min": dt = cfl * min_i v_i (v: a per-particle time-step bound)."""
    T = warp_dtype(dtype)
    use_max = reduce == "max"

    @wp.kernel(enable_backward=False, module="unique")
    def partial(values: wp.array(dtype=T), n: int, out: wp.array(dtype=T)):
        # thread b of nb reduces values b, b + nb, b + 2 nb, ... (neighbouring threads read neighbouring values:
        # coalesced); max and min do not depend on the order, so any split gives the same bits
        b = wp.tid()
        nb = out.shape[0]
        m = T(0.0)
        if wp.static(not use_max):
            m = T(1.0e30)
        for k in range(b, n, nb):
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


class DeviceClock:
    """Time, time step and step counter on the device, and the dt choice from a per-particle bound.

    reduce="min": dt = cfl * min_i bound_i; reduce="max": dt = cfl / max_i rate_i. dt <= dt_max, and (growth > 0)
    dt <= growth * the last dt. ``t_stop`` (host value, baked into a recorded plan) is where steps are clipped."""

    def __init__(self, dtype: str, device: str, n: int, reduce: str, cfl: float, dt_max: float, growth: float = 0.0,
                 t_stop: float = float("inf")):
        self.dtype, self.device, self.n = dtype, device, int(n)
        self.T = warp_dtype(dtype)
        self.cfl, self.dt_max, self.growth, self.t_stop = float(cfl), float(dt_max), float(growth), float(t_stop)
        self.clock = wp.zeros(3, dtype=self.T, device=device)
        self.counter = wp.zeros(1, dtype=wp.int32, device=device)
        self._partial, self._choose = clock_kernels(dtype, reduce)
        # a tree of partial reductions, each BLOCK times shorter, down to at most BLOCK values for the one-thread
        # choose (a single thread over all n / BLOCK partials took 0.37 ms of a 2.4 ms step at 4 M on an H200)
        sizes, m = [], self.n
        while m > BLOCK:
            m = blocks(m)
            sizes.append(m)
        self._levels = [wp.zeros(k, dtype=self.T, device=device) for k in sizes]
        self._nb = sizes[-1] if sizes else self.n

    @property
    def kernels(self) -> tuple:
        """The clock's Warp kernels, the partial reduction and the choice of dt (to compile them before a run)."""
        return self._partial, self._choose

    def choose(self, values) -> None:
        """Choose dt from `values` (the first n entries) and advance t and the step counter (device work only)."""
        T = self.T
        src, n = values, self.n
        for level in self._levels:
            wp.launch(self._partial, dim=level.shape[0], inputs=[src, n, level], device=self.device)
            src, n = level, level.shape[0]
        wp.launch(self._choose, dim=1, inputs=[src, n, T(self.cfl), T(self.dt_max), T(self.growth),
                                               T(self.t_stop), self.clock, self.counter], device=self.device)

    def read(self) -> tuple:
        """(t, dt, last dt > 0, steps) on the host (one synchronisation)."""
        t, dt, last = (float(v) for v in self.clock.numpy())
        return t, dt, last, int(self.counter.numpy()[0])
