"""Markdown tables from the JSON of bench/validation/sw_validation.py or bench/validation/wcsph_validation.py (what docs/validation.md
shows): one table per bench table and error, a row per operator choice, the error at each resolution and the
observed orders.

    python bench/validation/tables_markdown.py out.json [--errors h_l1 front_error]
"""

import argparse
import json
import math
from collections import OrderedDict


def fmt(v):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    return f"{v:.3g}"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("json")
    ap.add_argument("--errors", nargs="+", default=None, help="only these errors (default: every error)")
    a = ap.parse_args(argv)
    rows = json.load(open(a.json))
    tables = OrderedDict()
    for r in rows:
        tables.setdefault(r["table"], OrderedDict()).setdefault(r.get("variant") or r.get("flux"), []).append(r)
    for table, variants in tables.items():
        first = next(iter(variants.values()))
        dxs = [r["dx"] for r in first]
        names = [n for n in first[0]["errors"] if a.errors is None or n in a.errors]
        for name in names:
            print(f"\n{table}, `{name}`:\n")
            print("| | " + " | ".join(f"dx {dx:g}" for dx in dxs) + " | orders | wall [s] |")
            print("|---" * (len(dxs) + 3) + "|")
            for label, rs in variants.items():
                vals = [r["errors"].get(name) if r["status"] == "ok" else None for r in rs]
                ords = []
                for k in range(len(rs) - 1):
                    e0, e1 = vals[k], vals[k + 1]
                    ords.append(fmt(math.log(e0 / e1) / math.log(rs[k]["dx"] / rs[k + 1]["dx"]))
                                if e0 and e1 and e0 > 0 and e1 > 0 else "–")
                cells = [fmt(v) if r["status"] == "ok" else f"failed (t = {fmt(_t(r))})" for v, r in zip(vals, rs)]
                print(f"| `{label}` | " + " | ".join(cells) + f" | {', '.join(ords)} | "
                      + ", ".join(f"{r['wall_s']:.2g}" for r in rs) + " |")


def _t(r):
    f = r.get("failure")
    if isinstance(f, str):
        try:
            import ast

            return ast.literal_eval(f).get("time")
        except (ValueError, SyntaxError):
            return None
    return None


if __name__ == "__main__":
    main()
