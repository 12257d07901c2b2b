"""The 3-D Taylor-Green vortex at Re = 1600 against the 512^3 spectral DNS (issue 18; docs/cases-3d.md).

``run`` runs ``taylor_green_3d`` at n^3 particles (dx = 2 pi / n) with one scheme and writes its kinetic-energy
history (the diagnostics series t, kinetic_energy, every ``--diag-every`` steps) with the run's record to
docs/tgv3d/SCHEME-N.csv; ``table`` prints the case's errors recomputed from those files (the same function the case
uses, warp_sph_schemes.wcsph.cases3d.tgv3d_dissipation_errors); ``plot`` draws eps(t) = -dE/dt of every stored run
against the reference (docs/tgv3d-dissipation.png). ``--tag`` marks an ablation (written to SCHEME-N-TAG.csv, a row
of its own in the table, its orders against the same scheme and tag; not drawn).

    python docs/taylor_green_3d.py run --n 16 [--scheme wcsph] [--diag-every 5] [--t-end 10] [--device cpu]
                                       [--set KEY=VALUE ...] [--slot SLOT=NAME ...] [--tag NAME]
    python docs/taylor_green_3d.py table
    python docs/taylor_green_3d.py plot [--out docs/tgv3d-dissipation.png]
"""

import argparse
import glob
import json
import os

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
RUNS = os.path.join(HERE, "tgv3d")


def _run(a):
    import warp_sph
    from warp_sph_schemes.wcsph.cases3d import TWO_PI
    from warp_sph.run.params import guess_value
    kw = dict(dx=TWO_PI / a.n, t_end=a.t_end, diag_every=a.diag_every, device=a.device)
    for item in a.set:  # further case / scheme parameters, as warp-sph run --set KEY=VALUE
        key, _, value = item.partition("=")
        kw[key] = guess_value(value)
    if a.scheme != "wcsph":
        kw["scheme"] = a.scheme
    ops = dict(item.partition("=")[::2] for item in a.slot) or None  # SLOT=NAME, as warp-sph run --slot
    r = warp_sph.simulate("taylor_green_3d", operators=ops, **kw)
    d = r.diagnostics
    rec = {"scheme": a.scheme, "n": a.n, "particles": r.particles, "steps": r.steps, "t": r.time,
           "status": r.status, "run_time_s": round(r.run_time_s, 2), "compile_time_s": round(r.compile_time_s, 2),
           "wall_time_s": round(r.wall_time_s, 2), "diag_every": a.diag_every, "device": a.device,
           "operators": r.operators, "tag": a.tag, "set": a.set + a.slot}  # the errors: recomputed by ``table``
    os.makedirs(RUNS, exist_ok=True)
    path = os.path.join(RUNS, f"{a.scheme}-{a.n}" + (f"-{a.tag}" if a.tag else "") + ".csv")
    with open(path, "w") as f:
        f.write("# " + json.dumps(rec) + "\n# t kinetic_energy (sum m |u|^2 / 2, rho0 = 1, box (2 pi)^3)\n")
        for t, e in zip(d["t"], d["kinetic_energy"]):
            f.write(f"{t:.10g} {e:.15g}\n")
    print(json.dumps(rec, indent=1))
    print(json.dumps({"errors": r.errors, "measures": r.measures}, indent=1))
    print("wrote", path)


def _load():
    out = []
    for path in sorted(glob.glob(os.path.join(RUNS, "*.csv"))):
        with open(path) as f:
            rec = json.loads(f.readline()[2:])
        t, ke = np.loadtxt(path, unpack=True)
        out.append((rec, t, ke))
    return sorted(out, key=lambda x: (x[0]["scheme"], x[0].get("tag") or "", x[0]["n"]))


def _table(a):
    """One row per stored run; the observed order p = log(e_coarse / e_fine) / log(n_fine / n_coarse) against the
    next coarser run of the same scheme (for dissipation_l2 and dissipation_peak_error)."""
    from warp_sph_schemes.wcsph.cases3d import TWO_PI, tgv3d_dissipation_errors
    print("| scheme | particles | steps | diag interval | t reached | run s (device) | dissipation_l2 (order) | "
          "dissipation_peak_error (order) | dissipation_peak_time_error | max eps at t | E(10) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    prev = {}
    for rec, t, ke in _load():
        e = tgv3d_dissipation_errors(t, ke / TWO_PI**3)
        orders = []
        key = (rec["scheme"], rec.get("tag") or "")
        for k in ("dissipation_l2", "dissipation_peak_error"):
            p = prev.get(key)
            orders.append(f" ({np.log(p[1][k] / e[k]) / np.log(rec['n'] / p[0]):.2f})" if p else "")
        prev[key] = (rec["n"], e)
        label = rec["scheme"] + (f" ({rec['tag']}: {' '.join(rec.get('set') or [])})" if rec.get("tag") else "")
        print(f"| {label} | {rec['n']}³ = {rec['particles']} | {rec['steps']} | {np.mean(np.diff(t)):.3f} | "
              f"{rec['t']:.3g} | {rec['run_time_s']:.0f} ({rec.get('device', 'cpu')}) | {e['dissipation_l2']:.3f}{orders[0]} | "
              f"{e['dissipation_peak_error']:.3f}{orders[1]} | {e['dissipation_peak_time_error']:.2f} | "
              f"{e['dissipation_peak']:.4f} at {e['dissipation_peak_time']:.2f} | {e['kinetic_energy_end']:.4f} |")


def _plot(a):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from warp_sph_schemes.wcsph.cases3d import TWO_PI, tgv3d_reference
    ref = tgv3d_reference()
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    ax[0].plot(ref[:, 0], ref[:, 2], "k-", lw=2, label="spectral DNS 512³ (HiOCFD C3.5)")
    ax[1].plot(ref[:, 0], ref[:, 1], "k-", lw=2, label="spectral DNS 512³")
    runs = [run for run in _load() if not run[0].get("tag")]  # ablations are in the table only
    sizes = sorted({rec["n"] for rec, _, _ in runs})
    for rec, t, ke in runs:
        E = ke / TWO_PI**3
        eps = -np.diff(E) / np.diff(t)
        colour = f"C{sizes.index(rec['n']) % 10}"  # one colour per size, one line style per scheme
        lab = f"{rec['scheme']} {rec['n']}³"
        ls = "-" if rec["scheme"] == "wcsph" else "--"
        ax[0].plot(0.5 * (t[1:] + t[:-1]), eps, ls, color=colour, lw=1, label=lab)
        ax[1].plot(t, E, ls, color=colour, lw=1, label=lab)
    ax[0].set(xlabel="t (convective times)", ylabel="ε = −dE/dt", xlim=(0, 10.5),
              title="dissipation rate (central differences, interval ≈ 0.06)")
    ax[1].set(xlabel="t (convective times)", ylabel="E = Σ m|u|²/2 / (ρ0 (2π)³)", xlim=(0, 10.5),
              title="kinetic energy")
    for x in ax:
        x.grid(alpha=0.3)
        x.legend(fontsize=8)
    fig.suptitle("taylor_green_3d, Re = 1600: SPH (12³-40³ on a CPU, 64³-192³ on H100 and H200 GPUs) against the spectral DNS")
    fig.tight_layout()
    fig.savefig(a.out, dpi=110)
    print("wrote", a.out)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--n", type=int, required=True, help="particles per side (dx = 2 pi / n)")
    r.add_argument("--scheme", default="wcsph")
    r.add_argument("--diag-every", type=int, default=5)
    r.add_argument("--t-end", type=float, default=10.0)
    r.add_argument("--device", default="cpu")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="another parameter of the case or scheme (repeatable), e.g. checkpoint=tg64.h5")
    r.add_argument("--slot", action="append", default=[], metavar="SLOT=NAME",
                   help="an operator for one slot (repeatable), e.g. viscosity=morris_tensor")
    r.add_argument("--tag", default="", help="an ablation's name: SCHEME-N-TAG.csv, not drawn by plot")
    sub.add_parser("table")
    p = sub.add_parser("plot")
    p.add_argument("--out", default=os.path.join(HERE, "tgv3d-dissipation.png"))
    a = ap.parse_args()
    {"run": _run, "table": _table, "plot": _plot}[a.cmd](a)


if __name__ == "__main__":
    main()
