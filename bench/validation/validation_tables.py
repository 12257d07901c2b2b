"""The table runner behind bench/validation/sw_validation.py and bench/validation/wcsph_validation.py: every operator choice on every
table's case at each resolution, each error with its observed order, the measures, the wall time and the status
(a failed run prints its step, time, particle and field)."""

import argparse
import json
import math
import time


def order(e0, e1, dx0, dx1):
    if not (e0 > 0 and e1 > 0 and math.isfinite(e0) and math.isfinite(e1)):
        return float("nan")
    return math.log(e0 / e1) / math.log(dx0 / dx1)


def main(doc, tables, variants, argv=None):
    """tables: name -> (case, parameters, resolutions, errors shown, measures shown); variants: label -> the
    operators of simulate() (a bare name or {slot: name})."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--tables", nargs="+", default=list(tables), choices=list(tables))
    ap.add_argument("--variants", nargs="+", default=list(variants), choices=list(variants))
    ap.add_argument("--device", default=None)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a parameter for every run (numbers are parsed)")
    ap.add_argument("--resolutions", nargs="+", type=float, default=None, help="instead of each table's own")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    import warp as wp
    import warp_sph

    dev = a.device or str(wp.get_device())
    extra = {}
    for kv in a.set:
        k, _, v = kv.partition("=")
        try:
            extra[k] = float(v) if any(c in v for c in ".e") else int(v)
        except ValueError:
            extra[k] = v
    print(f"device: {wp.get_device(dev).name} ({dev}), float64" + (f", {extra}" if extra else ""))
    rows = []
    for table in a.tables:
        case, kw, dxs, errs, meas = tables[table]
        dxs = tuple(a.resolutions) if a.resolutions else dxs
        kw = {**kw, **extra}
        print(f"\n## {table}: {case} {kw}", flush=True)
        for label in a.variants:
            ops = variants[label]
            warp_sph.simulate(case, operators=ops, dx=dxs[0], device=dev, max_steps=3, **kw)  # compile first
            res = []
            for dx in dxs:
                t0 = time.perf_counter()
                r = warp_sph.simulate(case, operators=ops, dx=dx, device=dev, **kw)
                res.append((dx, r, time.perf_counter() - t0))
                rows.append(dict(table=table, case=case, variant=label, operators=r.operators, dx=dx,
                                 status=r.status, steps=r.steps, wall_s=res[-1][2], errors=r.errors,
                                 measures=r.measures, params=kw, failure=None if r.failure is None
                                 else str(r.failure)))
            for name in errs + meas:
                vals = [(r.errors | r.measures).get(name, float("nan")) if r.status == "ok" else float("nan")
                        for _, r, _ in res]
                ords = ([f"{order(vals[k], vals[k + 1], dxs[k], dxs[k + 1]):5.2f}" for k in range(len(dxs) - 1)]
                        if name in errs else [])
                print(f"  {label:26s} {name:22s} " + " ".join(f"{v:10.4g}" for v in vals)
                      + ("   orders " + " ".join(ords) if ords else ""))
            walls = " ".join(f"{w:7.2f}" for _, _, w in res)
            status = " ".join(r.status if r.status == "ok" else
                              f"{r.status}(step {r.failure.get('step')}, t {r.failure.get('time', 0):.4g}, "
                              f"{r.failure.get('field')}: {r.failure.get('reason')})"
                              if isinstance(r.failure, dict) else f"{r.status}({r.failure})" for _, r, _ in res)
            print(f"  {label:26s} {'wall [s]':22s} {walls}   {status}", flush=True)
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(rows, fh, indent=1, default=str)
