"""The SPHINX pair to first order (sphinx / sphinx_strong, docs/sphinx.md): conservative and dual exactly, exact for
constants and linear fields on every row it solves — on jittered sets with smoothing lengths varying +-30 % per
particle, in 1-, 2- and 3-D, periodic or bounded, float64 and float32 — where consistent_linear's regularised
moments stay at a few per cent; first order under refinement where consistent_linear stalls. CPU; tolerances with
the measurements behind them."""

import numpy as np
import pytest

import warp_sph
from warp_sph.particles import jittered_lattice, make_set, smooth_field_at
from warp_sph.tools.refinement import gap_volumes
from warp_sph.tools.verify import interior_mask, verify_operator


def varied(n, dim, jitter=0.3, hvar=0.3, seed=1, volumes="uniform"):
    """A periodic jittered set with h varying by +-hvar per particle (white noise); volumes "uniform" (dx^d) or
    "voronoi" (1-D: half the gaps on either side)."""
    q = jittered_lattice(n, dim, jitter=jitter, seed=seed)
    h = q.h * (1 + hvar * np.random.default_rng(seed + dim).uniform(-1, 1, q.n))
    w = gap_volumes(q.positions[:, 0]) if volumes == "voronoi" else q.volumes
    return warp_sph.Particles(q.positions, w, h, box=q.box, periodic=q.periodic)


def linear_error(ev, p, op, mask=None):
    """max over rows (the mask) of |D(a.x + 0.7) - a| / |a|."""
    a = np.array([0.8, -1.3, 0.6])[: p.dim]
    g = ev.gradient(p.positions @ a + 0.7, op)
    keep = interior_mask(p, 1.01 * ev.radius) if mask is None else mask
    return float(np.max(np.linalg.norm(g[keep] - a, axis=1)) / np.linalg.norm(a))


def l2_error(ev, p, op):
    f, exact = smooth_field_at(p.positions, p.box)
    g = ev.gradient(f, op)
    return float(np.sqrt(np.sum((g - exact) ** 2) / np.sum(exact**2)))


@pytest.mark.parametrize("dim,n", [(1, 64), (2, 12), (3, 8)])
def test_exact_for_linear_fields_conservative_and_dual(dim, n):
    # measured (dim 1 / 2 / 3): moments 1.3e-11 / 2.5e-14 / ~1e-13 (max), linear error ~1e-11, against
    # consistent_linear's 8e-2 / 9e-2 / 6e-2
    p = varied(n, dim, volumes="voronoi" if dim == 1 else "uniform")
    ev = warp_sph.Evaluator(p)
    rep = ev.row_sum("sphinx")[1]
    assert rep.moment_exact and rep.moment_residual <= 1e-10 and rep.moment_inexact == 0 and rep.residual <= 1e-12
    assert linear_error(ev, p, "sphinx") <= 1e-9 and linear_error(ev, p, "sphinx_strong") <= 1e-9
    assert np.max(np.linalg.norm(ev.gradient(np.ones(p.n), "sphinx"), axis=1) * p.h) <= 1e-11
    rng = np.random.default_rng(dim)
    f, g = rng.standard_normal(p.n), rng.standard_normal(p.n)
    Df, Dsg = ev.gradient(f, "sphinx"), ev.gradient(g, "sphinx_strong")
    w = p.volumes[:, None]
    scale = float((w * np.abs(Df * g[:, None])).sum())
    assert np.abs((w * Df * g[:, None]).sum(axis=0) + (w * Dsg * f[:, None]).sum(axis=0)).sum() <= 1e-12 * scale
    assert np.linalg.norm((w * Df).sum(axis=0)) <= 1e-13 * float((w * np.abs(Df)).sum())
    lin = warp_sph.Evaluator(p).row_sum("consistent_linear")[1]
    assert lin.moment_residual > 1e-2 and not lin.moment_exact


def test_first_order_where_consistent_linear_stalls():
    # 1-D, 30 % jitter, +-30 % h (white noise), volumes from the gaps, n = 32 ... 256 (measured: sphinx 3.5e-2 ->
    # 6.0e-3, fitted order 0.87 (0.97 / 0.82 with seeds 2 / 3); consistent_linear 3.9e-2 -> 1.2e-2, order 0.55 (0.34 /
    # 0.49), its moments at 3-4 % whatever n)
    ns = np.array([32, 64, 128, 256])
    errs = {op: [] for op in ("sphinx", "consistent_linear")}
    for n in ns:
        p = varied(n, 1, volumes="voronoi")
        ev = warp_sph.Evaluator(p)
        for op in errs:
            errs[op].append(l2_error(ev, p, op))
    order = {op: -np.polyfit(np.log(ns), np.log(e), 1)[0] for op, e in errs.items()}
    assert order["sphinx"] >= 0.75 and order["consistent_linear"] < 0.65, (order, errs)
    assert errs["sphinx"][-1] < 0.6 * errs["consistent_linear"][-1]


def test_volumes_that_do_not_integrate_make_the_correction_grow():
    # docs/sphinx.md §2: conservative and linearly exact on a periodic set means the volumes must integrate
    # gradients; 1-D jittered positions with uniform volumes do not, and the least-norm correction grows with n
    # (measured max |A_ij| over lacome_consistent's: 2.15 / 6.14 at n = 32 / 128, against 1.14 / 1.30 with gap
    # volumes). Where it cannot be met at all (seed 2), the best correction found is kept, exact for constants and
    # conservative, and the report counts the rows left inexact.
    def growth(volumes, seed=1):
        out = []
        for n in (32, 128):
            ev = warp_sph.Evaluator(varied(n, 1, volumes=volumes, seed=seed))
            out.append(np.abs(ev.flux_pairs("sphinx")[2]).max() / np.abs(ev.flux_pairs("lacome_consistent")[2]).max())
        return out

    uni, vor = growth("uniform"), growth("voronoi")
    assert uni[1] > 2 * uni[0] and uni[1] > 3 and vor[1] < 1.6
    p = varied(32, 1, seed=2)
    ev = warp_sph.Evaluator(p)
    rep = ev.row_sum("sphinx")[1]
    assert rep.moment_inexact > 0 and rep.moment_residual > 1e-3 and rep.residual <= 1e-12
    Df = ev.gradient(np.cos(2 * np.pi * p.positions[:, 0]), "sphinx")
    assert np.all(np.isfinite(Df)) and abs((p.volumes * Df[:, 0]).sum()) <= 1e-13 * np.abs(Df).sum() * p.volumes.max()


def test_bounded_set_exact_on_rows_with_a_complete_support():
    # a free boundary (truncated block): rows with a cut support are left free and counted; every solved row is
    # exact, the weak form conservative to round-off (measured: 64 solved / 36 free at n = 10, moments 2e-14)
    p = make_set("truncated", 10, 2)
    ev = warp_sph.Evaluator(p)
    rep = ev.row_sum("sphinx")[1]
    assert rep.free_rows > 0 and rep.solved_rows + rep.free_rows == p.n and rep.moment_residual <= 1e-10
    mask = interior_mask(p, 1.01 * ev.radius, every_face=True)
    assert mask.sum() > 0 and linear_error(ev, p, "sphinx", mask) <= 1e-9
    Df = ev.gradient(np.random.default_rng(0).standard_normal(p.n), "sphinx")
    assert np.linalg.norm((p.volumes[:, None] * Df).sum(axis=0)) <= 1e-13 * float(np.abs(Df).sum() * p.volumes[0])
    row, = verify_operator("sphinx", sets=("truncated",), dims=(2,), levels=1)
    assert row.checks["exact_linear"] == "ok" and row.checks["conservative"] == "ok"


def test_float32_reaches_its_tolerance_and_does_not_raise():
    # measured: moments 1.5e-6 / 6.2e-6 at n = 10 / 20 (tolerance 1e-5); the row stage stalls at its round-off
    # floor (2.3e-5 at n = 20, |q| 170), which is reported (stalled, usable), not refused
    for n in (10, 20):
        p = varied(n, 2)
        ev = warp_sph.Evaluator(p, dtype="float32")
        rep = ev.row_sum("sphinx")[1]
        assert rep.usable and rep.moment_residual <= 1e-5
        assert linear_error(ev, p, "sphinx") <= 5e-4  # verify's float32 "exact" (measured 3.2e-4 at n = 20)


def test_verify_declares_and_checks_linear_exactness_and_prints_the_order():
    row, = verify_operator("sphinx", sets=("jittered",), dims=(2,), levels=2)
    assert row.checks["exact_linear"] == "ok" and row.checks["adjoint"] == "ok" and row.checks["conservative"] == "ok"
    assert row.linear_error <= 1e-10 and row.order >= 0.9  # measured 1.15
    cl, = verify_operator("consistent_linear", sets=("jittered",), dims=(2,), levels=1)
    assert cl.checks["exact_linear"] == "violated" and cl.linear_error > 1e-3
    with pytest.raises(warp_sph.InputError, match="moment_solve='exact' needs the first-moment correction"):
        warp_sph.plugin.OperatorSpec(name="bad_exact", pair=warp_sph.operator_info("classic").pair, summary="",
                                     formula="", exact_constant=True, exact_linear=False, conservative=False,
                                     adjoint=None, moment_solve="exact")


def test_refinement_tables_regenerate_their_committed_1d_part():
    # docs/sphinx-refinement.md is generated by `warp-sph refine [--large --device cuda] --write`; its first three 1-D
    # rows (the quick mode) rerun here to 1e-4 (CPU, float64), so the committed tables are the code's
    import json
    import os

    from warp_sph.tools import refinement

    root = os.path.join(os.path.dirname(__file__), "..")
    with open(os.path.join(root, refinement.DATA)) as fh:
        committed = {(r["dim"], r["h"], r["operator"]): r for r in json.load(fh)["rows"]}
    res = refinement.refine("quick", operators=("sphinx", "consistent_linear"), h_fields=("noise",))
    for row in res["rows"]:
        ref = committed[(row["dim"], row["h"], row["operator"])]
        k = len(row["runs"])
        assert ref["n"][:k] == row["n"]
        for got, want in zip(row["runs"], ref["runs"][:k]):
            # the committed tables are the CPU's; CUDA's reduction order moves the regularised solve's stopping
            # point (consistent_linear: 2.4e-6 relative on an H200)
            assert got["error"] == pytest.approx(want["error"], rel=1e-4)
            assert got["weak"] == pytest.approx(want["weak"], rel=1e-4)
    table = {r["operator"]: r for r in committed.values() if r["dim"] == 1 and r["h"] == "noise"}
    assert table["sphinx"]["order"] >= 0.9 and table["consistent_linear"]["order"] < 0.7
    with open(os.path.join(root, refinement.PAGE)) as fh:
        assert "warp-sph refine" in (text := fh.read()) and "--write" in text
