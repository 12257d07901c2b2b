"""Worked inverse problem (2) of issue 19: recover a bed bump from shallow-water gauge data by gradient descent
through a differentiable run (docs/inverse-shallow-water.md).

"Reality": a lake at rest (H0 = 1 m, walls at 0 and 25 m) over a Gaussian bed bump Z(x) = A exp(-((x - xb)/s)^2)
with A = 0.5 m, xb = 13 m, s = 1.5 m, and a surface hump 0.1 exp(-((x - 4)/2)^2) released at t = 0. It is run on a fine
lattice (dx = 0.05, order 2, renormalised_conservative) and the surface H = h + Z is recorded at four gauges (x = 7, 10, 16,
20 m) every 0.02 s for 5 s; 2 mm of Gaussian noise is added.

The model: dx = 0.25 on 30 %-jittered particles (100), order 2 (MUSCL + minmod, SSP-RK2), with the flux operator under comparison; the bed is
the same Gaussian family with unknown (A, xb, s) and the initial surface is known (so the initial depth
h0 = H0 + eta0 - Z changes with the bed). The loss is half the mean squared misfit of the gauges (surface interpolated
linearly at the gauge positions) over the noise variance; its gradient comes from warp_sph.adjoint_run
(dL/dZ - dL/dh0 + the direct dL/dZ of H = h + Z at the gauges, chained to (A, xb, s) in numpy) and scipy's L-BFGS-B minimises it from (0.2, 11, 2.5).

    python docs/inverse_shallow_water.py [--out docs/inverse-shallow-water.png] [--json FILE]
"""

import argparse
import os
import json
import time

import numpy as np
from scipy.optimize import minimize

from warp_sph import gradient_of_run
from warp_sph import build_solver

CASE = "lake_at_rest"
H0 = 1.0
TRUTH = np.array([0.5, 13.0, 1.5])  # A, xb, s
START = np.array([0.2, 11.0, 2.5])
BOUNDS = [(0.02, 0.8), (5.0, 20.0), (0.5, 4.0)]
UNIT = np.array([0.1, 1.0, 0.5])  # the optimiser's variables: (A, xb, s) / UNIT (a unit step is a sizeable change)
GAUGES = np.array([7.0, 10.0, 16.0, 20.0])
T_END, EVERY_T = 5.0, 0.02
NOISE = 2e-3
OPERATORS = ("renormalised_conservative", "lacome_consistent")


def bed(x, th):
    A, xb, s = th
    e = np.exp(-((x - xb) / s) ** 2)
    return A * e, np.stack([e, A * e * 2 * (x - xb) / s**2, A * e * 2 * (x - xb) ** 2 / s**3])  # Z, dZ/d(A, xb, s)


def eta0(x):
    return 0.1 * np.exp(-(((x - 4.0) / 2.0) ** 2))


def interpolation(x, xs):
    """The (len(xs), N) matrix of linear interpolation of particle values (x, unsorted) at xs."""
    order = np.argsort(x)
    xo = x[order]
    P = np.zeros((len(xs), len(x)))
    for g, xg in enumerate(xs):
        k = int(np.clip(np.searchsorted(xo, xg) - 1, 0, len(xo) - 2))
        t = (xg - xo[k]) / (xo[k + 1] - xo[k])
        P[g, order[k]], P[g, order[k + 1]] = 1 - t, t
    return P


class Model:
    def __init__(self, flux, dx, jitter, order, seed=4):
        self.kw = dict(dx=dx, jitter=jitter, seed=seed, order=order, H0=H0, dtype="float64", device="cpu",
                       operators={"flux": flux})
        self.x = build_solver(CASE, **self.kw).fields()["x"]
        self.P = interpolation(self.x, GAUGES)
        # dt fixed (the gauges' times must not move with the bed): 0.8 of the forward run's first choice at the truth
        self.dt = None
        self.dt = 0.8 * self.run(TRUTH, lambda f, m: (0.0, {}), steps=1).dt[0]
        self.every = max(1, int(round(EVERY_T / self.dt)))
        self.dt = EVERY_T / self.every
        self.steps = int(round(T_END / self.dt))
        self.obs = tuple(range(self.every, self.steps + 1, self.every))

    def initial(self, th):
        Z, dZ = bed(self.x, th)
        return {"bed": Z, "depth": np.maximum(H0 + eta0(self.x) - Z, 0.0)}, dZ

    def run(self, th, loss, steps=None, wrt=(), k=None):
        ini, _ = self.initial(th)
        return gradient_of_run(CASE, loss, wrt=wrt, steps=steps or self.steps, dt=self.dt, checkpoint_every=k,
                                  loss_at=None if steps else self.obs, initial=ini, **self.kw)

    def gauges(self, th):
        rec = {}

        Zg = self.P @ self.initial(th)[0]["bed"]

        def loss(f, m):
            rec[m] = self.P @ f["depth"] + Zg  # the surface H = h + Z at the gauges
            return 0.0, {}

        self.run(th, loss)
        return np.array([rec[m] for m in self.obs])  # (times, gauges)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="docs/inverse-shallow-water.png")
    ap.add_argument("--json")
    ap.add_argument("--maxiter", type=int, default=40)
    args = ap.parse_args(argv)
    if os.environ.get("WARP_SPH_SMOKE"):  # the test suite's smoke run of this page's command: one iteration
        args.maxiter = 1
    t_all = time.perf_counter()
    ref = Model("renormalised_conservative", 0.05, 0.0, 2)
    t0 = time.perf_counter()
    data_clean = ref.gauges(TRUTH)
    t_ref = time.perf_counter() - t0
    rng = np.random.default_rng(19)
    data = data_clean + NOISE * rng.standard_normal(data_clean.shape)
    print(f"reference: {ref.x.size} particles, dt {ref.dt:.4g}, {ref.steps} steps, {t_ref:.1f} s; "
          f"{data.size} gauge readings, noise {NOISE * 1e3:g} mm")
    results = {}
    for flux in OPERATORS:
        m = Model(flux, 0.25, 0.3, 2)
        index = {t: r for r, t in enumerate(m.obs)}
        scale = 1.0 / (NOISE**2 * data.size)
        hist = []

        direct = {}  # dL/dZ of the surface's own Z term, summed over the gauge readings (each step once)

        def loss(f, step):
            r = m.P @ f["depth"] + direct["Zg"] - data[index[step]]
            if step not in direct["seen"]:  # (the backward sweep calls the loss again for its cotangent)
                direct["seen"].add(step)
                direct["sum"] = direct["sum"] + scale * r
            return 0.5 * scale * float(r @ r), {"depth": scale * (m.P.T @ r)}

        def fun(p):
            th = p * UNIT
            ini, dZ = m.initial(th)
            direct.update(Zg=m.P @ ini["bed"], sum=np.zeros(len(GAUGES)), seen=set())
            res = m.run(th, loss, wrt=("bed", "depth"))
            direct_Z = m.P.T @ direct["sum"]
            wet = H0 + eta0(m.x) - ini["bed"] > 0  # h0 = H0 + eta0 - Z where wet
            gZ = res.gradients["bed"] - np.where(wet, res.gradients["depth"], 0.0) + direct_Z
            hist.append((res.value, th.copy(), res.seconds["forward"], res.seconds["backward"]))
            return res.value, UNIT * (dZ @ gZ)

        t0 = time.perf_counter()
        misfit_truth = fun(TRUTH / UNIT)[0]
        hist.clear()
        opt = minimize(fun, START / UNIT, jac=True, method="L-BFGS-B", bounds=[(a / u, b / u) for (a, b), u in
                                                                            zip(BOUNDS, UNIT)],
                       options={"maxiter": args.maxiter, "ftol": 1e-10, "gtol": 1e-6})
        wall = time.perf_counter() - t0
        th = opt.x * UNIT
        err = th - TRUTH
        fw = np.mean([h[2] for h in hist])
        bw = np.mean([h[3] for h in hist])
        results[flux] = {"theta": th.tolist(), "error": err.tolist(), "misfit": float(opt.fun),
                         "misfit_at_truth": float(misfit_truth), "iterations": int(opt.nit),
                         "evaluations": int(opt.nfev), "wall_s": wall, "forward_s": fw, "backward_s": bw,
                         "history": [h[0] for h in hist], "steps": m.steps, "dt": m.dt,
                         "gauges_fit": m.gauges(th).tolist(), "message": str(opt.message)}
        print(f"{flux:26s} A = {th[0]:.4f} ({err[0]:+.4f}) xb = {th[1]:.3f} ({err[1]:+.3f}) s = {th[2]:.3f} "
              f"({err[2]:+.3f}); misfit {opt.fun:.3f} (at the truth {misfit_truth:.3f}); {opt.nit} iterations, "
              f"{opt.nfev} gradient runs, {wall:.1f} s ({m.steps} steps: forward {fw:.2f} s, backward {bw:.2f} s "
              f"per run)")
    print(f"total {time.perf_counter() - t_all:.0f} s")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({"truth": TRUTH.tolist(), "start": START.tolist(), "results": results}, fh, indent=1)
    if args.out:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(1, 3, figsize=(15, 4.2))
        xs = np.linspace(0, 25, 501)
        ax[0].plot(xs, bed(xs, TRUTH)[0], "k-", lw=2, label="truth")
        ax[0].plot(xs, bed(xs, START)[0], "k:", label="start")
        for flux, c in zip(OPERATORS, ("C0", "C3")):
            ax[0].plot(xs, bed(xs, np.array(results[flux]["theta"]))[0], "--", color=c, label=flux)
            ax[1].semilogy(results[flux]["history"], "-o", ms=3, color=c, label=flux)
        for gx in GAUGES:
            ax[0].axvline(gx, color="0.8", lw=0.8)
        ax[0].set(xlabel="x (m)", ylabel="bed Z (m)", title="recovered bed (grey: gauges)")
        ax[0].legend(fontsize=8)
        ax[1].set(xlabel="loss evaluation (L-BFGS-B)", ylabel="misfit / noise variance", title="convergence")
        ax[1].legend(fontsize=8)
        t = np.arange(1, data.shape[0] + 1) * EVERY_T
        g = 2
        ax[2].plot(t, data[:, g], ".", color="0.5", ms=2, label="data (reference + noise)")
        for flux, c in zip(OPERATORS, ("C0", "C3")):
            ax[2].plot(t, np.array(results[flux]["gauges_fit"])[:, g], "-", color=c, label=flux)
        ax[2].set(xlabel="t (s)", ylabel="depth (m)", title=f"gauge at x = {GAUGES[g]:g} m")
        ax[2].legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(args.out, dpi=120)
        print(f"figure: {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
