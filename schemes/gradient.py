"""The `gradient` pseudo-scheme: one operator evaluation on a verification set, timed, against the exact gradient.

Its cases (gradient_lattice, gradient_jittered, gradient_graded, gradient_truncated) put the operators of the
registry on the same footing as the schemes in a study: a smooth field prod_a sin(2 pi x_a / L_a + phase_a) on the
set kind named by the case, its gradient through the operator in the `gradient` slot, the errors l1 and l2 (vector
norms of D f - grad f weighted by the particle volumes, relative to |grad f|) and linf (max |D f - grad f| over
max |grad f|) over all particles, and the time of one evaluation (the median of `repeats` after a warm-up that
compiles and builds the correction matrices and grad h).
"""

from __future__ import annotations

import time

import numpy as np
import warp as wp

from warp_sph.plugin import (SETS, CaseSpec, Evaluator, InputError, Param, RunResult, SchemeSpec, Validation, make_set,
                             smooth_field)


def _errors(res, params) -> dict:
    f = res.fields
    err = np.linalg.norm(f["gradient"] - f["exact_gradient"], axis=1)
    scale = np.linalg.norm(f["exact_gradient"], axis=1)
    w = f["volume"]
    return {"l1": float(np.sum(w * err) / np.sum(w * scale)),
            "l2": float(np.sqrt(np.sum(w * err**2) / np.sum(w * scale**2))),
            "linf": float(err.max() / scale.max())}


def run(case, params: dict, ops: dict) -> RunResult:
    t_wall0 = time.perf_counter()
    dim = int(params["dim"])
    n = max(4, int(round(1.0 / float(params["dx"]))))
    p = make_set(case.setup(params), n, dim, h_factor=float(params["h_factor"]), seed=int(params["seed"]))
    op = ops["gradient"]
    t0 = time.perf_counter()
    ev = Evaluator(p, params["kernel"], params["dtype"], params["device"])
    f, exact = smooth_field(p)
    fw = ev.device_values(f)
    out = ev.output(1)
    ev.launch(op, fw, out)  # warm-up: compiles, builds B and grad h where needed
    wp.synchronize_device(ev.device)
    warmup = time.perf_counter() - t0
    times = []
    for _ in range(max(1, int(params["repeats"]))):
        wp.synchronize_device(ev.device)
        t1 = time.perf_counter()
        ev.launch(op, fw, out)
        wp.synchronize_device(ev.device)
        times.append(time.perf_counter() - t1)
    D = ev.to_user(out.numpy()[:, 0, :dim].astype(np.float64))
    t = float(np.median(times))
    res = RunResult(case=case.name, scheme="gradient", operators=dict(ops), params=dict(params), status="ok",
                    steps=1, particles=p.n, wall_time_s=time.perf_counter() - t_wall0, compile_time_s=warmup,
                    run_time_s=t, particle_steps_per_s=p.n / t if t > 0 else float("nan"),
                    fields={"x": p.positions, "field": f, "gradient": D, "exact_gradient": exact, "volume": p.volumes,
                            "smoothing_length": p.h},
                    summary={"dim": dim, "pairs": int(ev.pair_counts().astype(np.int64).sum()), "times": times,
                             "correction_fallbacks": ev.info(op).fallbacks})
    res.params["device"] = ev.device
    res.errors, res.measures = case.evaluate(res, params)
    return res


def check_operators(ops: dict, params: dict) -> None:
    # the verification set of a case fixes its disorder (gradient_jittered: 0.2 dx): a jitter would be ignored
    if float(params["jitter"]):
        raise InputError(f"jitter = {params['jitter']:g}: the operator-level cases evaluate on the fixed "
                         f"verification sets, whose disorder is the case's (gradient_jittered: 0.2 dx of jitter); "
                         f"use gradient_jittered, or a scheme case for a jitter of your own")


SCHEME = SchemeSpec(
    name="gradient",
    summary="one operator evaluation on a verification set, timed, against the exact gradient of a smooth field",
    # default: renormalised, first order on every verification set (l2 at n = 32: 0.018 lattice, 0.022 jittered,
    # 0.022 graded, 0.037 truncated); classic saturates on disordered and truncated sets (0.094, 0.18: issue 38)
    slots={"gradient": ("renormalised", "the operator evaluated")},
    check_operators=check_operators,
    run=run,
    particles=lambda case, p: (max(4, int(round(1.0 / float(p["dx"])))) ** int(p["dim"]), int(p["dim"])),
    bytes_per_particle={1: 400, 2: 600, 3: 1500},  # the Evaluator's set, correction matrices, list and outputs
    params={"dim": Param(2, "dimension (1, 2 or 3)", int, choices=(1, 2, 3)),
            "repeats": Param(5, "timed evaluations (median) after the warm-up", int, low=1)},
    fields=("x", "field", "gradient", "exact_gradient", "volume", "smoothing_length"),
)

CASES = [CaseSpec(name=f"gradient_{kind}", scheme="gradient",
                  units="nondimensional: positions in the side of the unit box, the field as given",
                  summary=f"gradient of a smooth field on the {kind} verification set (unit box, dx = 1/n)",
                  params={"dx": (1 / 32, "particle spacing (n = 1/dx per axis)"),
                          "t_end": Param(0.0, "unused (one evaluation, not time-stepped)", float, low=0.0)},
                  setup=(lambda k: lambda params: k)(kind), errors=_errors, error_names=("l1", "l2", "linf"),
                  primary="l2", reference="docs/theory.md §2, §7",
                  validation=Validation(0.05, "exact: the gradient of the smooth field; bound 5 % (L2) at n = 32",
                                        quick=(1 / 8, 1 / 16, 1 / 32), full=(1 / 16, 1 / 32, 1 / 64, 1 / 128)))
           for kind in SETS]
