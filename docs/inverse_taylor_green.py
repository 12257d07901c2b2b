"""Worked inverse problem (1) of issue 19: recover the viscosity from a Taylor-Green decay by gradient descent
through a differentiable wcsph run, comparing operators (docs/inverse-taylor-green.md).

"Reality" (the data): the kinetic energy of the 2-D periodic Taylor-Green vortex at a known viscosity nu = 0.01
(Re = 100), read every 0.02 s up to T = 0.3 s and normalised by its initial value, with 0.3 % Gaussian noise. Two
sources: ``exact`` — the continuum decay E(t)/E(0) = exp(-16 pi^2 nu t); ``run`` — a wcsph run on a finer lattice
(dx = 1/64, the scheme's default operators), which carries that run's own discretisation error.

The model: dx = 1/32 (1024 particles), the operators under comparison (divergence / pressure gradient / viscosity
Laplacian), dt fixed, its energy ratio at the reading times. The loss is half the sum of squared misfits over the
noise variance; its gradient with respect to nu comes from one warp_sph.gradient_of_run call (dL/du at
each reading: the misfit times m u / E(0)); gradient descent with the secant step (1-D quasi-Newton) minimises it
over log(nu / 0.01) from nu = 0.025.

    python docs/inverse_taylor_green.py [--out docs/inverse-taylor-green.png] [--json FILE] [--data exact run]
"""

import argparse
import os
import json
import time

import numpy as np
import warp_sph
from warp_sph import gradient_of_run
from warp_sph import build_solver

CASE = "taylor_green"
NU_TRUE, NU_START = 0.01, 0.025
DX, DX_REF = 1.0 / 32, 1.0 / 64
T_END, EVERY_T, DT = 0.3, 0.02, 8e-4
NOISE = 3e-3
#: (divergence, pressure gradient, viscosity): the pairs under comparison
PAIRS = (("renormalised", "renormalised_conservative", "morris_normalised"),
         ("classic", "conservative", "morris_normalised"),
         ("renormalised", "renormalised_conservative", "morris"),
         ("classic", "conservative", "morris"))


def _ops(pair):
    return {"divergence": pair[0], "pressure_gradient": pair[1], "viscosity": pair[2]}


def exact_ratio(times, nu):
    return np.exp(-16 * np.pi**2 * nu * times)


def reference_ratio(times, nu):
    """E(t)/E(0) of a wcsph run at dx = 1/64 with the default operators, read at `times` (linear interpolation of
    its diagnostics)."""
    res = warp_sph.simulate(CASE, dx=DX_REF, t_end=float(times[-1]), Re=1.0 / nu, diag_every=5, dtype="float64")
    d = res.diagnostics
    return np.interp(times, d["t"], d["kinetic_energy"]) / d["kinetic_energy"][0], res


class Model:
    """The differentiable model of one operator pair and its loss against data read at `steps`."""

    def __init__(self, pair, data, steps):
        self.ops, self.data, self.steps = _ops(pair), data, steps
        self.kw = dict(dx=DX, dtype="float64", operators=self.ops)
        s = build_solver(CASE, **self.kw)
        self.m = s.fields()["mass"]
        u = s.fields()["velocity"]
        self.E0 = 0.5 * float(self.m @ (u * u).sum(1))
        self.history = []
        self.verbose = False

    def loss(self, f, step):
        u = f["velocity"]
        k = self.steps.index(step)
        r = 0.5 * float(self.m @ (u * u).sum(1)) / self.E0
        e = (r - self.data[k]) / NOISE
        return 0.5 * e * e, {"velocity": (e / NOISE / self.E0) * self.m[:, None] * u}

    def __call__(self, theta):
        nu = NU_TRUE * float(np.exp(theta[0]))
        res = gradient_of_run(CASE, self.loss, wrt=("nu",), steps=self.steps[-1], dt=DT, loss_at=self.steps,
                                 initial={"nu": nu}, **self.kw)
        g = res.gradients["nu"] * nu  # d/d(log nu)
        self.history.append((nu, res.value, res.seconds["forward"] + res.seconds["backward"]))
        if self.verbose:
            print(f"    nu = {nu:.6f}: loss {res.value:.6g}, dL/dlog(nu) {g:.4g} ({self.history[-1][2]:.1f} s)",
                  flush=True)
        return res.value, np.array([g])

    def ratios(self, nu):
        res = gradient_of_run(CASE, lambda f, m: (0.0, {}), wrt=(), steps=self.steps[-1], dt=DT,
                                 loss_at=self.steps, initial={"nu": nu}, **self.kw)
        return res


def secant(model, theta0, first=0.25, max_step=0.5, tol=1e-5, maxiter=20):
    """Minimise the model's loss over theta = log(nu / NU_TRUE) by gradient descent with the secant (1-D
    quasi-Newton) step: theta_{k+1} = theta_k - g_k (theta_k - theta_{k-1}) / (g_k - g_{k-1}), the first step
    `first` against the gradient, every step capped at `max_step` (a factor e^0.5 in nu), until the step is below
    `tol` (a relative change of nu of 1e-5). Returns (theta, loss, iterations)."""
    th, (f, g) = theta0, model(np.array([theta0]))
    g = float(g[0])
    step = -np.sign(g) * first
    for it in range(1, maxiter + 1):
        th_new = th + float(np.clip(step, -max_step, max_step))
        f_new, g_new = model(np.array([th_new]))
        g_new = float(g_new[0])
        curv = (g_new - g) / (th_new - th)
        th, f, g = th_new, f_new, g_new
        step = -g / curv if curv > 0 else -np.sign(g) * max_step  # no positive curvature: go downhill, capped
        if abs(step) < tol:
            return th, f, it
    return th, f, maxiter


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", nargs="+", choices=("exact", "run"), default=["exact", "run"])
    ap.add_argument("--pairs", type=int, nargs="+", default=list(range(len(PAIRS))),
                    help="indices into PAIRS (default: all)")
    ap.add_argument("--out", default=None, help="figure (png)")
    ap.add_argument("--json", default=None)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--verbose", action="store_true", help="print every gradient evaluation")
    ap.add_argument("--replot", metavar="JSON", help="only redraw --out from an earlier --json file")
    args = ap.parse_args(argv)
    smoke = bool(os.environ.get("WARP_SPH_SMOKE"))  # the test suite's smoke run: one pair, one secant step
    if args.replot:
        with open(args.replot) as fh:
            d = json.load(fh)
        _figure(args.out, d["rows"], {k: (np.array(v[0]), np.array(v[1]), 0.0) for k, v in d["data"].items()},
                np.array(d["times"]))
        return 0
    every = int(round(EVERY_T / DT))
    nsteps = int(round(T_END / DT))
    steps = list(range(every, nsteps + 1, every))
    if smoke:  # two readings of the exact data
        steps, nsteps, args.data = steps[:2], steps[1], args.data[:1]
    times = np.array(steps) * DT
    rng = np.random.default_rng(args.seed)
    sources = {}
    for src in args.data:
        t0 = time.perf_counter()
        clean = exact_ratio(times, NU_TRUE) if src == "exact" else reference_ratio(times, NU_TRUE)[0]
        sources[src] = (clean, clean + NOISE * rng.standard_normal(len(times)), time.perf_counter() - t0)
    print(f"cpu float64; model dx = 1/{round(1 / DX)}, dt = {DT:g}, {nsteps} steps, {len(steps)} readings of "
          f"E(t)/E(0), "
          f"noise {NOISE:g}; truth nu = {NU_TRUE:g}, start {NU_START:g}")
    rows = []
    for src, (clean, data, t_data) in sources.items():
        for ip in (args.pairs[:1] if smoke else args.pairs):
            pair = PAIRS[ip]
            model = Model(pair, data, steps)
            model.verbose = args.verbose
            t0 = time.perf_counter()
            theta, value, iterations = secant(model, np.log(NU_START / NU_TRUE), maxiter=1 if smoke else 20)
            wall = time.perf_counter() - t0
            nu = NU_TRUE * float(np.exp(theta))
            truth_loss = model(np.array([0.0]))[0]
            model.history.pop()
            row = {"data": src, "divergence": pair[0], "pressure_gradient": pair[1], "viscosity": pair[2],
                   "nu": nu, "nu_error": nu / NU_TRUE - 1.0, "loss": float(value), "loss_at_truth": float(truth_loss),
                   "iterations": iterations, "gradient_runs": len(model.history), "seconds": wall,
                   "seconds_per_gradient": float(np.mean([h[2] for h in model.history])),
                   "history": [[h[0], h[1]] for h in model.history]}
            rows.append(row)
            print(f"{src:5s} {pair[0]:>12s}/{pair[1]:<26s} {pair[2]:18s} nu = {nu:.6f} "
                  f"({100 * row['nu_error']:+.2f} %) "
                  f"loss {row['loss']:.3g} (truth {truth_loss:.3g}) {row['iterations']} it, "
                  f"{row['gradient_runs']} gradients, {wall:.0f} s", flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"rows": rows, "times": times.tolist(),
                       "data": {k: [v[0].tolist(), v[1].tolist()] for k, v in sources.items()}}, fh, indent=1)
    if args.out:
        _figure(args.out, rows, sources, times)
    return 0


def _figure(path, rows, sources, times):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    for src, (clean, data, _) in sources.items():
        ax[0].plot(times, data, "o", ms=3, label=f"data ({src}, noisy)")
    ax[0].plot(times, exact_ratio(times, NU_TRUE), "k-", lw=0.8, label=f"exact, nu = {NU_TRUE:g}")
    ax[0].set_xlabel("t")
    ax[0].set_ylabel("E(t) / E(0)")
    ax[0].legend(fontsize=7)
    for r in rows:
        h = np.array(r["history"])
        ax[1].plot(np.arange(1, len(h) + 1), h[:, 0], "o-" if r["data"] == "exact" else "s--", ms=3,
                   label=f"{r['data']}: {r['divergence']}/{r['pressure_gradient']}, {r['viscosity']}")
    ax[1].axhline(NU_TRUE, color="k", lw=0.8)
    ax[1].set_xlabel("gradient evaluation")
    ax[1].set_ylabel("nu")
    ax[1].legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    raise SystemExit(main())
