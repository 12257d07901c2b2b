"""The cost of differentiating an operator evaluation (issue 19), and proof that the forward path is unchanged.

    python bench/backward.py                          # backward vs forward, 2-D jittered periodic set, CPU
    python bench/backward.py --n 96 --device cuda     # the same on a GPU
    python bench/backward.py --forward-only --cold    # default path only: module identities, cold compile, speed

Backward vs forward, per operator: the forward time of the default path (min of --repeat), the vjp's recording of
the evaluation on the tape (backward-enabled kernels, ingredients and row-sum solve included) and its backward
pass (adjoint kernels and, for the consistent operators, the adjoint CG solve), their ratio to the forward, the
bytes the tapes hold (arrays and their gradients: Warp's backward replays the pairs, nothing per pair is kept), and
the compile time of the backward variants in a fresh kernel cache (--cold; the forward one beside it).

--forward-only runs nothing of the differentiable code, so it runs against an older copy of the package too
(--package DIR loads warp_sph from DIR/warp_sph, e.g. DIR filled by `git archive <commit> warp_sph | tar -x -C DIR`;
an editable install would otherwise win over PYTHONPATH): the module identities of the default kernels (name = content hash: identical names are identical kernels, the same cache entries, the same compile time),
their cold compile time and their speed. --identities FILE writes the identities, --compare FILE lists the
differences against such a file.

On the CPU the default forward path splits gather launches over $WARP_SPH_THREADS threads (default: the cores);
the backward-enabled kernels run as one launch (a tape records plain launches only), so --threads 1 (the default
here) compares like with like; the forward time with all threads is printed beside it.
"""

import argparse
import itertools
import json
import os
import subprocess
import sys
import tempfile
import time

OPERATORS = ["classic", "renormalised", "lacome", "lacome_consistent"]


def forward_identities():
    """Module names (content hashes) of the default kernels of every operator: gradient passes (1-3 D, both dtypes,
    1-2 components, ordered or not), correction passes, flux pairs, row-sum passes and pair lists."""
    import warp_sph
    from warp_sph.neighbours import gather
    from warp_sph.ops import passes as factory, rowsum_kernels as rowsum, spec as registry

    warp_sph.base.config.init()
    out = {}
    for op, kern, dim, dtype, comp, gh, ordered in itertools.product(
            warp_sph.operator_names(), ["wendland_c2", "cubic"], [1, 2, 3], ["float64", "float32"], [1, 2],
            [True, False], [True, False]):
        k = factory.gradient_kernel(op, kern, dim, (True,) * dim, dtype, comp, gh, ordered=ordered)
        out[f"gradient {op} {kern} {dim}D {dtype} k={comp} grad_h={gh} ordered={ordered}"] = k.module.name
    for kern, dim, dtype, form, gh, ordered, surf in itertools.product(
            ["wendland_c2", "cubic"], [1, 2, 3], ["float64", "float32"], ["mean_h", "own_h"], [False, True],
            [True, False], [False, True]):
        k = factory.correction_kernel(kern, dim, (True,) * dim, dtype, form, gh, ordered, surf)
        out[f"correction {kern} {dim}D {dtype} {form} grad_h={gh} ordered={ordered} surface={surf}"] = k.module.name
    for op in warp_sph.operator_names():
        spec = registry.operator_info(op)
        for dim, ordered in itertools.product([1, 2], [True, False]):
            if spec.flux_pair is not None:
                k = factory.flux_pair_kernel(op, "wendland_c2", dim, (True,) * dim, "float64", ordered)[0]
                out[f"flux_pair {op} {dim}D ordered={ordered}"] = k.module.name
            if spec.needs_row_sum:
                k = rowsum.system_kernel(op, "wendland_c2", dim, (True,) * dim, "float64", ordered)
                out[f"row_sum {op} {dim}D ordered={ordered}"] = k.module.name
    for dim, ordered in itertools.product([1, 2], [True, False]):
        out[f"row_sum_matvec {dim}D ordered={ordered}"] = rowsum.matvec_kernel(
            "wendland_c2", dim, (True,) * dim, "float64", ordered).module.name
    for fill in (True, False):
        out[f"pair_list fill={fill}"] = gather._pair_list_pass("float64", (True, True), fill)[0].module.name
    return out


def make_set(n: int, dim: int):
    import numpy as np

    import warp_sph

    p = warp_sph.jittered_lattice(n, dim, jitter=0.2, seed=3)
    rng = np.random.default_rng(0)
    h = p.h * (1 + 0.2 * rng.uniform(-1, 1, p.n))
    p = warp_sph.Particles(p.positions, p.volumes, h, box=p.box, periodic=p.periodic)
    return p, np.sin(2 * np.pi * p.positions[:, 0]) + 0.3 * rng.standard_normal(p.n), rng


def forward_speed(args):
    """First call (compile or cache load included) and min-of-repeats time of the default forward path."""
    import warp as wp

    import warp_sph

    p, f, _ = make_set(args.n, args.dim)
    rows = {}
    for op in args.operators:
        t0 = time.perf_counter()
        ev = warp_sph.Evaluator(p, dtype="float64", device=args.device)
        ev.gradient(f, op)
        wp.synchronize_device(ev.device)
        first = time.perf_counter() - t0
        best = float("inf")
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            ev.gradient(f, op)
            wp.synchronize_device(ev.device)
            best = min(best, time.perf_counter() - t0)
        rows[op] = {"first_call_s": first, "forward_s": best}
    return rows


def in_fresh_cache(flag: str, args) -> dict:
    """Run this script's --_child mode in a subprocess with an empty kernel cache of its own (the user's cache is
    not touched: WARP_CACHE_PATH points the child at a temporary directory, caching stays on there)."""
    with tempfile.TemporaryDirectory(prefix="warp-cold-") as d:
        env = dict(os.environ, WARP_CACHE_PATH=d)
        cmd = [sys.executable, __file__, flag, "--n", str(args.n), "--dim", str(args.dim), "--device", args.device,
               "--repeat", "1", "--operators", ",".join(args.operators)] + \
            (["--package", args.package] if args.package else [])
        out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def backward_rows(args):
    import numpy as np
    import warp as wp

    import warp_sph

    p, f, rng = make_set(args.n, args.dim)
    cot = rng.standard_normal((p.n, args.dim))
    rows = {}
    for op in args.operators:
        ev = warp_sph.Evaluator(p, dtype="float64", device=args.device, differentiable=True)
        t0 = time.perf_counter()
        adj = ev.vjp(f, cot, op)
        first = time.perf_counter() - t0
        fwd = float("inf")
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            ev.gradient(f, op)
            wp.synchronize_device(ev.device)
            fwd = min(fwd, time.perf_counter() - t0)
        rec, back, total = float("inf"), float("inf"), float("inf")
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            adj = ev.vjp(f, cot, op)
            total = min(total, time.perf_counter() - t0)
            rec, back = min(rec, adj.seconds["forward"]), min(back, adj.seconds["backward"])
        info = ev.info(op)
        solve = info.row_sum.seconds if info.row_sum is not None else 0.0  # the forward solve (memoised by ev)
        data = p.n * (3 + 1 + 1 + 1) * 8 + p.n * 3 * 8  # x, h, w, f and the output (float64)
        rows[op] = {"n": p.n, "forward_s": fwd, "forward_solve_s": solve, "record_s": rec, "backward_s": back, "vjp_s": total,
                    "vjp_over_forward": total / fwd, "backward_over_forward": back / fwd,
                    "tape_bytes": adj.tape_bytes[0], "grad_bytes": adj.tape_bytes[1], "data_bytes": data,
                    "first_vjp_s": first, "adjoint_cg_iterations": adj.row_sum.iterations if adj.row_sum else 0,
                    "finite": bool(np.all(np.isfinite(adj.positions)))}
    return rows


def child_cold_backward(args):
    """In a fresh cache: the first forward (compile of the default kernels) and then the first vjp (compile of the
    backward variants), per operator."""
    import warp as wp

    import warp_sph

    p, f, rng = make_set(args.n, args.dim)
    cot = rng.standard_normal((p.n, args.dim))
    rows = {}
    wp.init()
    for op in args.operators:
        ev = warp_sph.Evaluator(p, dtype="float64", device=args.device, differentiable=True)
        t0 = time.perf_counter()
        ev.gradient(f, op)
        t1 = time.perf_counter()
        ev.vjp(f, cot, op)
        t2 = time.perf_counter()
        rows[op] = {"forward_first_s": t1 - t0, "vjp_first_s": t2 - t1}
    return rows


def device_name(device: str) -> str:
    import warp as wp

    import warp_sph

    warp_sph.base.config.init()
    d = wp.get_device(warp_sph.base.config.resolve_device(device))
    return f"{d.alias} ({d.name}), Warp {wp.__version__}"


def load_package(root: str) -> None:
    """Import warp_sph from root/warp_sph (an older copy) before anything imports the installed one."""
    import importlib.util

    init = os.path.join(root, "warp_sph", "__init__.py")
    spec = importlib.util.spec_from_file_location("warp_sph", init,
                                                  submodule_search_locations=[os.path.dirname(init)])
    module = importlib.util.module_from_spec(spec)
    sys.modules["warp_sph"] = module
    spec.loader.exec_module(module)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=64, help="particles per axis (default 64: 4096 in 2-D)")
    ap.add_argument("--dim", type=int, default=2)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--threads", type=int, default=1, help="CPU threads of the forward path (default 1)")
    ap.add_argument("--operators", default=",".join(OPERATORS))
    ap.add_argument("--forward-only", action="store_true", help="the default path only (runs on older checkouts)")
    ap.add_argument("--cold", action="store_true", help="also compile in a fresh kernel cache (subprocess)")
    ap.add_argument("--identities", help="write the default kernels' module identities to this JSON file")
    ap.add_argument("--compare", help="compare the default kernels' module identities with this JSON file")
    ap.add_argument("--json", help="write the results to this JSON file")
    ap.add_argument("--package", help="load warp_sph from DIR/warp_sph (with --forward-only: an older copy)")
    ap.add_argument("--_child", choices=["forward", "backward"], help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.package:
        load_package(args.package)
    args.operators = [o for o in args.operators.split(",") if o]
    os.environ["WARP_SPH_THREADS"] = str(args.threads)
    if args._child:
        rows = forward_speed(args) if args._child == "forward" else child_cold_backward(args)
        print(json.dumps(rows))
        return 0

    import warp_sph

    print(f"device: {device_name(args.device)}; warp_sph from {os.path.dirname(warp_sph.__file__)}")
    result = {"device": device_name(args.device), "n": args.n, "dim": args.dim, "threads": args.threads}
    ids = forward_identities()
    result["identities"] = len(ids)
    print(f"default-path kernels: {len(ids)} variants, {len(set(ids.values()))} distinct modules")
    if args.identities:
        with open(args.identities, "w", encoding="utf-8") as fh:
            json.dump(ids, fh, indent=1, sort_keys=True)
    if args.compare:
        with open(args.compare, encoding="utf-8") as fh:
            ref = json.load(fh)
        diff = sorted(k for k in set(ref) | set(ids) if ref.get(k) != ids.get(k))
        result["identity_differences"] = len(diff)
        print(f"against {args.compare}: {len(diff)} of {len(set(ref) | set(ids))} differ" +
              "".join(f"\n  {k}: {ref.get(k)} -> {ids.get(k)}" for k in diff[:20]))

    fw = forward_speed(args)
    result["forward"] = fw
    print(f"\ndefault forward path, {args.dim}-D, {args.n ** args.dim} particles, {args.threads} thread(s):")
    for op, r in fw.items():
        print(f"  {op:28s} forward {1e3 * r['forward_s']:8.2f} ms   first call {r['first_call_s']:.2f} s")
    if args.cold:
        cold = in_fresh_cache("--_child=forward", args)
        result["forward_cold"] = cold
        print("  in a fresh kernel cache (compile included), first call per operator, in order:")
        for op, r in cold.items():
            print(f"  {op:28s} first call {r['first_call_s']:.2f} s   forward {1e3 * r['forward_s']:8.2f} ms")
    if not args.forward_only:
        rows = backward_rows(args)
        result["backward"] = rows
        print(f"\nvjp (one evaluation, cotangent -> dL/d values, positions, h, volumes), float64:")
        print(f"  {'operator':28s} {'forward':>9s} {'record':>9s} {'backward':>9s} {'vjp':>9s} {'vjp/fwd':>8s} "
              f"{'bwd/fwd':>8s} {'tape MB':>8s} {'grad MB':>8s} {'data MB':>8s}")
        for op, r in rows.items():
            print(f"  {op:28s} {1e3 * r['forward_s']:7.2f}ms {1e3 * r['record_s']:7.2f}ms "
                  f"{1e3 * r['backward_s']:7.2f}ms {1e3 * r['vjp_s']:7.2f}ms {r['vjp_over_forward']:8.2f} "
                  f"{r['backward_over_forward']:8.2f} {r['tape_bytes'] / 1e6:8.3f} {r['grad_bytes'] / 1e6:8.3f} "
                  f"{r['data_bytes'] / 1e6:8.3f}" +
                  (f"  (forward row-sum solve {1e3 * r['forward_solve_s']:.0f} ms, once per set; adjoint CG "
                   f"{r['adjoint_cg_iterations']} it.)" if r["adjoint_cg_iterations"] else ""))
        if args.cold:
            cold = in_fresh_cache("--_child=backward", args)
            result["backward_cold"] = cold
            print("  in a fresh kernel cache, per operator in order (compile included):")
            for op, r in cold.items():
                print(f"  {op:28s} first forward {r['forward_first_s']:6.2f} s   first vjp {r['vjp_first_s']:6.2f} s")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(result, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
