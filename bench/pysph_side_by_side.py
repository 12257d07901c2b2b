"""warp-sph against PySPH on the same CPU, measured in one run: the 2-D dam break at dx = 0.03, 1 and 2 threads.

    python bench/pysph_side_by_side.py --pysph-python /tmp/pysph-venv/bin/python          # t_end 0.6, 3 repeats
    python bench/pysph_side_by_side.py --pysph-python /tmp/pysph-venv/bin/python --repeats 5 --json out.json
    python bench/pysph_side_by_side.py                     # no PySPH: warp-sph only, the PySPH column skipped

PySPH is not a dependency: install it in a virtual environment of its own and name its interpreter, e.g.

    python -m venv /tmp/pysph-venv && /tmp/pysph-venv/bin/pip install pysph==1.0b2

It runs as a subprocess of that interpreter: its own example `pysph.examples.dam_break_2d` (scheme wcsph, the
example's defaults) is set up with `--openmp --disable-output -q --tf T_END` under OMP_NUM_THREADS = 1 or 2, and
only `solver.solve()` is timed; the set-up (on the first call the Cython/C compilation of the generated
extension, later its load from ~/.pysph) is timed apart. warp-sph runs the same function as `bench/targets.py
cpu` (`targets._dam_break`: the classic/conservative pairing, the sorted, fused CPU path, WARP_SPH_THREADS = 1
or 2), float32 and float64, with the case parameters set to PySPH's example where the case allows; its compile
time (kernels built or loaded from Warp's cache) is reported apart and not in the rate (the rate is the run
loop's: fluid particles x steps / loop seconds).

The two codes alternate within each repeat (the order flips every repeat) so that a change of machine load hits
both; min and median over the repeats are printed, with the load average before each run.
Particle-steps are counted the same way on both sides: (fluid + wall particles) x steps and fluid x steps.
Both run to the same t_end, so "wall s per simulated s" is the figure a user waits for (the two codes choose
their own time steps: their step counts are printed).

What is the same: column 1 x 2 in a 4 x 4 tank, dx = 0.03, h = 1.3 dx, Wendland C2 (PySPH's WendlandQuintic
in 2-D), rho0 = 1000, Tait gamma = 7, c0 = 10 sqrt(2 g 2) = 62.6 m/s, g = 9.81, Monaghan artificial viscosity
alpha = 0.1 (beta = 0), no laminar viscosity, no density diffusion, one force evaluation per step, adaptive dt
with cfl 0.3 on h / (c0 + ...) and sqrt(h / |a|). What differs (not settable in warp-sph's case, or the scheme
itself): see DIFFERENCES below; the script prints them.
"""

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

#: warp-sph's dam_break parameters chosen to match PySPH 1.0b2's dam_break_2d.py (scheme wcsph)
MATCHED = {"kernel": "wendland_c2", "h_factor": 1.3, "c0": 10.0, "alpha": 0.1, "nu": 0.0, "diffusion": "none",
           "cfl": 0.3, "shifting": False}  # PySPH's example does not shift

DIFFERENCES = """\
Same in both: column 1 x 2 in a 4 x 4 tank, dx = 0.03, h = 1.3 dx, Wendland C2, rho0 = 1000, Tait gamma = 7,
  c0 = 10 sqrt(2 g 2), alpha = 0.1 (beta = 0), nu = 0, no density diffusion, one force evaluation per step,
  adaptive dt with cfl = 0.3, same t_end.
Differs (PySPH dam_break_2d.py, scheme wcsph | warp-sph dam_break as run here):
  walls       4 layers of dynamic boundary particles (continuity from the fluid, Tait EOS with the Hughes-Graham
              clamp rho >= rho0, integrated like the fluid) | 3 layers of Adami generalised walls (pressure
              extrapolated from the fluid each step, free-slip, clamp p >= 0); PySPH's tank is open at the top
  fluid       PySPH 34 x 67 particles (centres x = 0.03 ... 1.02, y = 0.03 ... 2.01) | 33 x 67; the
              particle counts are printed and each side's rate uses its own
  momentum    Monaghan: -sum_j m_j (p_i/rho_i^2 + p_j/rho_j^2) grad W_ij | -(1/rho_i) sum_j V_j (p_i + p_j)
              grad W_ij (the `conservative` operator; targets.py's classic/conservative pairing)
  continuity  sum_j m_j (u_i - u_j).grad W_ij | -rho_i sum_j V_j (u_j - u_i).grad W_ij (`classic`); PySPH's
              walls take part in it with their own evolving density
  XSPH        PySPH adds XSPHCorrection (eps = 0.5) to the fluid's position update | none
  h           PySPH updates h from the density each step (update_h, Ferrari) | h fixed at 1.3 dx
  integrator  PEC (predict with the previous step's rates, evaluate, correct) | symplectic position Verlet
              (drift-kick-drift); both one rate evaluation per step
  dt          cfl * min(h_min / max(c0 + |h v_ij.x_ij / r^2|), sqrt(h_min / max|a|)), damped over the first 50
              steps (n_damp) | cfl * min_i min(h / (c0 + |u_i|), sqrt(h / |a_i|)); step counts are printed
  p_bg / EOS  Tait with p = 0 at rho0 for both; PySPH's B uses c0 of the example (same value)
  arithmetic  PySPH float64 (C via Cython, OpenMP) | warp-sph float32 and float64 (Warp CPU kernels, its own
              thread pool)"""


# ---------------------------------------------------------------------------------------------- environment


def cpu_model():
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def loadavg():
    try:
        with open("/proc/loadavg") as fh:
            return float(fh.read().split()[0])
    except OSError:
        return float("nan")


def git_rev():
    """HEAD's short hash, + '-dirty' where the library's own sources (warp_sph/, schemes/, operators/) differ from
    it in this checkout."""
    try:
        rev = subprocess.run(["git", "-C", HERE, "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                             check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", HERE, "status", "--porcelain", "--", "../warp_sph", "../schemes",
                                "../operators"], capture_output=True, text=True, check=True).stdout.strip()
        return rev + ("-dirty" if dirty else "")
    except Exception:
        return "?"


# --------------------------------------------------------------------------------------------------- PySPH

#: run inside PySPH's interpreter: set up its example, time solve() alone, print one JSON line
PYSPH_DRIVER = r"""
import json, sys, time
t0 = time.perf_counter()
from pysph.examples.dam_break_2d import DamBreak2D
import pysph, compyle, Cython, numpy
app = DamBreak2D()
app.setup(sys.argv[1:])
t1 = time.perf_counter()
s = app.solver
t2 = time.perf_counter()
s.solve(False)
t3 = time.perf_counter()
n = {pa.name: pa.get_number_of_particles() for pa in app.particles}
fluid = [pa for pa in app.particles if pa.name == "fluid"][0]
print("PYSPH_RESULT " + json.dumps(dict(
    setup_s=t1 - t0, solve_s=t3 - t2, steps=int(s.count), t=float(s.t), fluid=n["fluid"],
    walls=n["boundary"], front=float(fluid.x.max()), kernel=type(s.kernel).__name__,
    integrator=type(s.integrator).__name__, cfl=float(s.cfl), openmp=True,
    versions=dict(pysph=pysph.__version__, compyle=compyle.__version__, cython=Cython.__version__,
                  numpy=numpy.__version__, python=sys.version.split()[0]))))
"""


def pysph_available(python):
    if not python:  # PySPH in this environment (pip install "warp-sph[bench]")?
        import importlib.util

        if importlib.util.find_spec("pysph") is None:
            return False, "no --pysph-python given and pysph is not importable here (pip install \"warp-sph[bench]\")"
        python = sys.executable
    if not os.path.exists(python):
        return False, f"{python} does not exist"
    p = subprocess.run([python, "-c", "import pysph; print(pysph.__version__)"], capture_output=True, text=True)
    if p.returncode != 0:
        return False, f"{python} cannot import pysph: {p.stderr.strip().splitlines()[-1] if p.stderr else '?'}"
    return True, p.stdout.strip()


def run_pysph(python, threads, t_end, workdir, timeout, wait_policy=""):
    env = dict(os.environ, OMP_NUM_THREADS=str(threads))
    if wait_policy:
        env["OMP_WAIT_POLICY"] = wait_policy
    out = tempfile.mkdtemp(prefix="pysph_db_", dir=workdir)
    argv = [python, "-c", PYSPH_DRIVER, "--openmp", "--disable-output", "-q", "--tf", repr(t_end), "-d", out]
    load = loadavg()
    p = subprocess.run(argv, capture_output=True, text=True, env=env, cwd=out, timeout=timeout)
    for line in p.stdout.splitlines():
        if line.startswith("PYSPH_RESULT "):
            r = json.loads(line[len("PYSPH_RESULT "):])
            r["load"] = load
            return r
    raise RuntimeError(f"PySPH run failed (exit {p.returncode}):\n{p.stdout[-2000:]}\n{p.stderr[-4000:]}")


# ------------------------------------------------------------------------------------------------ warp-sph


def run_ours(threads, dtype, t_end, params):
    import targets

    os.environ["WARP_SPH_THREADS"] = str(threads)
    load = loadavg()
    t0 = time.perf_counter()
    r, _ = targets._dam_break("cpu", 0.03, 0, dtype, False, t_end, params=params)
    wall = time.perf_counter() - t0
    walls = int(r.summary["wall_particles"])
    return dict(setup_s=wall - r.run_time_s, compile_s=r.compile_time_s, solve_s=r.run_time_s, steps=int(r.steps),
                t=float(r.time), fluid=int(r.particles), walls=walls, front=float(r.fields["x"][:, 0].max()),
                status=r.status, load=load)


# --------------------------------------------------------------------------------------------------- table


def rates(r):
    return dict(all=(r["fluid"] + r["walls"]) * r["steps"] / r["solve_s"], fluid=r["fluid"] * r["steps"] / r["solve_s"],
                per_sim_s=r["solve_s"] / r["t"])


def summarise(runs):
    rs = [rates(r) for r in runs]
    out = {}
    for k in ("all", "fluid"):
        v = [x[k] for x in rs]
        out[k] = (max(v), statistics.median(v))  # best (fastest) and median rate
    v = [x["per_sim_s"] for x in rs]
    out["per_sim_s"] = (min(v), statistics.median(v))
    out["loads"] = (min(r["load"] for r in runs), max(r["load"] for r in runs))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pysph-python", default=os.environ.get("PYSPH_PYTHON", ""),
                    help="interpreter of a virtual environment with PySPH installed ($PYSPH_PYTHON)")
    ap.add_argument("--t-end", type=float, default=0.6, help="simulated time of every run (both codes)")
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--dtypes", nargs="+", default=["float32", "float64"])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--skins", type=float, nargs="+", default=[0.0, 0.15],
                    help="warp-sph rows per neighbour_skin (0: every pass queries the grid; > 0: the neighbour list)")
    ap.add_argument("--timeout", type=float, default=1800.0, help="seconds allowed per PySPH subprocess")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a matched warp-sph parameter (e.g. diffusion=molteni, cfl=0.25)")
    ap.add_argument("--omp-wait-policy", default="", choices=("", "active", "passive"),
                    help="OMP_WAIT_POLICY for PySPH (default: unset, libgomp's spin-then-sleep). On a machine whose "
                         "cores other processes use, PySPH's 2-thread OpenMP run can slow by 10-20x while its "
                         "threads spin at barriers; 'passive' avoids that (say which was used)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()

    params = dict(MATCHED)
    for kv in args.set:
        k, v = kv.split("=", 1)
        params[k] = type(params[k])(v) if k in params and not isinstance(params[k], str) else v
    ok, pysph_msg = pysph_available(args.pysph_python)
    if ok and not args.pysph_python:
        args.pysph_python = sys.executable  # PySPH installed beside warp-sph (the bench extra)
    if not ok:
        print(f"PySPH NOT AVAILABLE ({pysph_msg}): the PySPH column is skipped; warp-sph is measured alone.\n"
              "  Install it apart (python -m venv /tmp/pysph-venv && /tmp/pysph-venv/bin/pip install pysph==1.0b2)"
              " and pass --pysph-python /tmp/pysph-venv/bin/python, or pip install \"warp-sph[bench]\" here.",
              flush=True)

    import warp as wp

    import warp_sph

    warp_sph.base.config.init()
    device = f"{cpu_model()}, {os.cpu_count()} logical CPU(s) visible"
    print(f"device: {device}; {platform.python_implementation()} {platform.python_version()}")
    print(f"warp {wp.__version__}, warp-sph {warp_sph.__version__} (git {git_rev()}); parameters {params}")
    print(DIFFERENCES)
    workdir = tempfile.mkdtemp(prefix="pysph_side_by_side_")

    # compile / load once per code, reported apart (first call: PySPH's Cython + C build if its cache is cold)
    compile_info = {}
    print("\nwarm-up (compile, excluded from the rates):", flush=True)
    import targets

    os.environ["WARP_SPH_THREADS"] = "1"
    for dtype in args.dtypes:
        for skin in args.skins:
            t0 = time.perf_counter()
            r = warp_sph.simulate("dam_break", dx=0.03, dtype=dtype, device="cpu", t_end=1.0, max_steps=2,
                                  operators=targets.PAIRING, **dict(params, neighbour_skin=skin))
            first = time.perf_counter() - t0
            compile_info[f"warp-sph {dtype} skin {skin:g}"] = dict(first_call_s=first, compile_s=r.compile_time_s)
            print(f"  warp-sph {dtype} skin {skin:g}: first call (2 steps) {first:.2f} s, of which Warp compile or "
                  f"cache load {r.compile_time_s:.2f} s", flush=True)
    versions = {}
    if ok:
        t0 = time.perf_counter()
        r = run_pysph(args.pysph_python, 1, 2e-3, workdir, args.timeout)
        versions = r["versions"]
        compile_info["pysph"] = dict(first_call_s=time.perf_counter() - t0, setup_s=r["setup_s"])
        print(f"  PySPH: first call {time.perf_counter() - t0:.2f} s (set-up incl. any compile {r['setup_s']:.2f} s);"
              f" kernel {r['kernel']}, integrator {r['integrator']}, cfl {r['cfl']}", flush=True)
        r = run_pysph(args.pysph_python, 1, 2e-3, workdir, args.timeout)
        compile_info["pysph"]["warm_setup_s"] = r["setup_s"]
        print(f"  PySPH: warm set-up (extension loaded from its cache) {r['setup_s']:.2f} s", flush=True)

    results = {}  # (code, dtype, threads) -> list of runs
    print(f"\nmeasured runs, t_end = {args.t_end}, {args.repeats} repeats, alternating:", flush=True)
    for rep in range(args.repeats):
        for threads in args.threads:
            jobs = [("warp-sph", d, skin) for d in args.dtypes for skin in args.skins]
            if ok:
                jobs.insert(0, ("PySPH", "float64", None))
            if rep % 2:
                jobs.reverse()
            for code, dtype, skin in jobs:
                if code == "PySPH":
                    r = run_pysph(args.pysph_python, threads, args.t_end, workdir, args.timeout, args.omp_wait_policy)
                    r.pop("versions", None)
                else:
                    r = run_ours(threads, dtype, args.t_end, dict(params, neighbour_skin=skin))
                results.setdefault((code, dtype, skin, threads), []).append(r)
                x = rates(r)
                label = code if skin is None else f"{code} skin {skin:g}"
                print(f"  rep {rep + 1} {label:17s} {dtype:7s} {threads} thr: {r['steps']:5d} steps to t = {r['t']:.4f}"
                      f" in {r['solve_s']:7.2f} s; {x['all']:.3e} p-steps/s with walls ({r['fluid']}+{r['walls']}),"
                      f" {x['fluid']:.3e} fluid; load {r['load']:.2f}; front x {r['front']:.3f} {r.get('status', '')}",
                      flush=True)

    print(f"\nDam break 2-D, dx = 0.03, to t = {args.t_end}; device: {device}")
    print(f"warp {wp.__version__}, warp-sph {warp_sph.__version__} (git {git_rev()}); PySPH "
          + (f"{versions.get('pysph')} (compyle {versions.get('compyle')}, Cython {versions.get('cython')}, numpy "
             f"{versions.get('numpy')}, Python {versions.get('python')}), OpenMP, OMP_WAIT_POLICY "
             f"{args.omp_wait_policy or 'unset'}" if ok else f"not run ({pysph_msg})"))
    print(f"best / median of {args.repeats}; rates in particle-steps/s; ratio = warp-sph / PySPH (same threads; "
          "for s per simulated s: PySPH / warp-sph, > 1 means warp-sph is faster)")
    hdr = (f"{'code':8s} {'skin':>4s} {'dtype':7s} {'thr':>3s} {'particles':>11s} {'steps':>6s} {'with walls':>21s} "
           f"{'fluid only':>21s} {'s per sim. s':>15s} {'ratio (walls)':>14s} {'ratio (fluid)':>14s} "
           f"{'ratio (s/sim s)':>16s} {'load':>9s}")
    print(hdr)
    print("-" * len(hdr))
    table = []
    for threads in args.threads:
        ref = summarise(results[("PySPH", "float64", None, threads)]) if ok else None
        keys = ([("PySPH", "float64", None)] if ok else []) + [("warp-sph", d, k) for d in args.dtypes
                                                                for k in args.skins]
        for code, dtype, skin in keys:
            runs = results[(code, dtype, skin, threads)]
            s = summarise(runs)
            r0 = runs[0]
            steps = sorted(r["steps"] for r in runs)
            if ref is not None and code != "PySPH":
                ratio = dict(all=(s["all"][0] / ref["all"][0], s["all"][1] / ref["all"][1]),
                             fluid=(s["fluid"][0] / ref["fluid"][0], s["fluid"][1] / ref["fluid"][1]),
                             per_sim_s=(ref["per_sim_s"][0] / s["per_sim_s"][0],
                                        ref["per_sim_s"][1] / s["per_sim_s"][1]))
                rtxt = [f"{ratio[k][0]:5.2f} / {ratio[k][1]:5.2f}" for k in ("all", "fluid", "per_sim_s")]
            else:
                ratio, rtxt = None, ["—", "—", "—"]
            skin_txt = "—" if skin is None else f"{skin:g}"
            print(f"{code:8s} {skin_txt:>4s} {dtype:7s} {threads:3d} {r0['fluid']:5d}+{r0['walls']:<5d} {steps[len(steps) // 2]:6d} "
                  f"{s['all'][0]:9.3e} / {s['all'][1]:9.3e} {s['fluid'][0]:9.3e} / {s['fluid'][1]:9.3e} "
                  f"{s['per_sim_s'][0]:6.2f} / {s['per_sim_s'][1]:6.2f} {rtxt[0]:>14s} {rtxt[1]:>14s} {rtxt[2]:>16s} "
                  f"{s['loads'][0]:4.1f}-{s['loads'][1]:<4.1f}")
            table.append(dict(code=code, dtype=dtype, neighbour_skin=skin, threads=threads, fluid=r0["fluid"], walls=r0["walls"],
                              steps=steps, summary=s, ratio=ratio, runs=runs))
    print("compile / set-up, excluded from the rates: " + "; ".join(
        f"{k}: " + ", ".join(f"{a} {b:.2f} s" for a, b in v.items()) for k, v in compile_info.items()))
    print("The machine is shared: the load average before each run is in the last column; treat the spread "
          "between best and median as the noise of this run.")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(dict(device=device, t_end=args.t_end, params=params, omp_wait_policy=args.omp_wait_policy,
                           pysph=versions if ok else pysph_msg,
                           warp=wp.__version__, warp_sph=warp_sph.__version__, git=git_rev(),
                           compile=compile_info, table=table), fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
