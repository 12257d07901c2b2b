# NOTE: no `from __future__ import annotations` here: Warp must evaluate kernel annotations.
"""A scheme written outside the package with public names only: heat conduction dT/dt = kappa lap T with the
Brookshaw (1985) SPH Laplacian 2 sum_j V_j (T_i - T_j) x_ij.gradW_ij / (r^2 + 0.01 h^2), forward Euler, on a
periodic lattice. tests/test_outside_scheme.py installs it through an entry point, as a third party would."""

import numpy as np
import warp as wp

from warp_sph.plugin import (CaseSpec, DeviceClock, FailureRecord, NeighbourGrid, SchemeSpec, Solver, StateVar,
                             StateVector, failure_recorder, gather_kernel, get_kernel, kernel_functions, pair_geometry,
                             register_failure, resolve_device, resolve_dtype, warp_types)

NONFINITE_T = register_failure("temperature", "non-finite")


def heat_kernels(kernel: str, dim: int, dtype: str, periodic: tuple):
    T, vec, _ = warp_types(dtype)
    kf = kernel_functions(kernel, dim, dtype)
    record = failure_recorder(dtype)

    @wp.struct
    class Args:
        kappa: T
        V: wp.array(dtype=T)
        temp: wp.array(dtype=T)
        rate: wp.array(dtype=T)
        bound: wp.array(dtype=T)
        h: wp.array(dtype=T)

    @wp.func
    def init(a: Args, i: int):
        return T(0.0)

    @wp.func
    def pair(a: Args, p: pair_geometry(dtype), s: T):
        hij = T(0.5) * (p.h_i + p.h_j)
        lap = T(2.0) * a.V[p.j] * (a.temp[p.i] - a.temp[p.j]) * kf.dWdr_r(p.r, hij) * p.r2 / (p.r2 + T(0.01) * hij * hij)
        return s + lap

    @wp.func
    def finish(a: Args, i: int, s: T):
        a.rate[i] = a.kappa * s
        a.bound[i] = T(0.25) * a.h[i] * a.h[i] / a.kappa

    @wp.kernel(enable_backward=False, module="unique")
    def health(temp: wp.array(dtype=T), clock: wp.array(dtype=T), counter: wp.array(dtype=wp.int32),
               fs: wp.array(dtype=wp.int32), fc: wp.array(dtype=wp.int32), ft: wp.array(dtype=T), fv: wp.array(dtype=T)):
        i = wp.tid()
        if fs[i] == 0:
            code = int(0)
            if not wp.isfinite(temp[i]):
                code = NONFINITE_T
            record(i, code, temp[i], clock, counter, fs, fc, ft, fv)

    return gather_kernel("heat_laplacian", dtype, periodic, False, Args, init, pair, finish), Args, health


class HeatSolver(Solver):
    integrators = ("euler",)

    def __init__(self, case, params, ops):
        dtype, device = resolve_dtype(params["dtype"]), resolve_device(params["device"])
        super().__init__(case, params, ops, device, dtype, "euler")
        n = int(round(1.0 / float(params["dx"])))
        g = (np.stack(np.meshgrid(*[np.arange(n)] * 2, indexing="ij"), -1).reshape(-1, 2) + 0.5) / n
        x3 = np.zeros((len(g), 3))
        x3[:, :2] = g
        T, vec, _ = warp_types(dtype)
        self.n = self.particles = len(g)
        self.x = wp.array(x3, dtype=vec, device=device)
        hval = 1.3 / n
        self.h = wp.array(np.full(self.n, hval), dtype=T, device=device)
        self.temp = wp.array(np.sin(2 * np.pi * g[:, 0]) * np.sin(2 * np.pi * g[:, 1]), dtype=T, device=device)
        self.rate = wp.zeros(self.n, dtype=T, device=device)
        self.bound = wp.zeros(self.n, dtype=T, device=device)
        R = get_kernel(params["kernel"]).support
        self.grid = NeighbourGrid(self.x, 2, R * hval, R, [[0.0, 1.0], [0.0, 1.0]], (True, True), dtype, device)
        self.grid.build(self.x)
        self.lap, Args, self.health = heat_kernels(params["kernel"], 2, dtype, (True, True))
        a = self.args = Args()
        a.kappa, a.V, a.temp, a.rate, a.bound, a.h = T(float(params["kappa"])), \
            wp.array(np.full(self.n, 1.0 / n**2), dtype=T, device=device), self.temp, self.rate, self.bound, self.h
        self.clock = DeviceClock(dtype, device, self.n, "min", float(params["cfl"]), 1.0, 0.0, float(params["t_end"]))
        self.failures = FailureRecord(dtype, device, self.n)
        self.state_vector = StateVector(dtype, device, self.clock, [StateVar("T", self.temp, self.rate)])
        self.state = {"temperature": self.temp}
        self.load([self.lap, self.health, *self.clock.kernels, *self.state_vector.kernels()])

    def rates(self):
        self.lap.launch(self.grid, self.x, self.h, self.args)

    def choose_dt(self):
        self.clock.choose(self.bound)

    def end_of_step(self):
        wp.launch(self.health, dim=self.n, inputs=[self.temp, self.clock.clock, self.clock.counter,
                                                   *self.failures.arrays], device=self.device)

    def record(self):
        t = self.temp.numpy()
        return {"t": float(self.clock.clock.numpy()[0]), "amplitude": float(np.abs(t).max())}

    def fields(self):
        return {"x": self.x.numpy()[:, :2].astype(np.float64), "temperature": self.temp.numpy().astype(np.float64)}


def _errors(res, params):
    a = res.diagnostics["amplitude"]
    t = res.diagnostics["t"]
    rate = float(np.polyfit(t, np.log(a / a[0]), 1)[0])
    exact = -8 * np.pi**2 * float(params["kappa"])
    return {"decay_rate_error": abs(rate - exact) / abs(exact), "decay_rate": rate}


SCHEME = SchemeSpec(name="heat", summary="heat conduction, Brookshaw Laplacian (an outside scheme)", slots={},
                    check_operators=lambda ops, params: None, build=HeatSolver,
                    params={"kappa": (0.01, "diffusivity"), "cfl": (0.5, "")})
CASES = [CaseSpec(name="heat_decay", scheme="heat", summary="sin 2 pi x sin 2 pi y decaying as exp(-8 pi^2 kappa t)",
                  params={"dx": (1 / 32, ""), "t_end": (1.0, "")}, setup=lambda p: None, errors=_errors,
                  error_names=("decay_rate_error",), measure_names=("decay_rate",))]
