"""The consistent weak operator (lacome_consistent, docs/theory.md section 2.7): its rows solved to the tolerance,
the sum and difference forms the same operator, weakly consistent where the sum forms diverge, and what it buys in
both schemes. Tolerances are stated with the measurements that justify them (CPU, float64)."""

import numpy as np
import pytest
import reference as ref

import warp_sph
from warp_sph import ConvergenceError
from warp_sph.tools.verify import verify_operator
from warp_sph.particles import make_set

CONSISTENT = ("lacome_consistent", "lacome_consistent_strong")


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_solved_rows_make_both_forms_one_operator(dim):
    # jittered periodic set with +-30 % smoothing lengths: rows solved to 1e-12, so D_c(f) - D_cs(f) = 2 f_i sum_j
    # w_j A_ij is at round-off, D_c is exact for constants and conservative at the same time
    p = make_set("jittered", {1: 32, 2: 16, 3: 8}[dim], dim, seed=3)
    rng = np.random.default_rng(dim)
    p = warp_sph.Particles(p.positions, p.volumes, p.h * (1 + 0.3 * rng.uniform(-1, 1, p.n)), box=p.box,
                           periodic=p.periodic)
    ev = warp_sph.Evaluator(p)
    f = rng.standard_normal(p.n)
    dc, dcs = ev.gradient(f, CONSISTENT[0]), ev.gradient(f, CONSISTENT[1])
    scale = np.abs(dc).max()
    assert np.max(np.abs(dc - dcs)) <= 1e-10 * scale
    assert np.max(np.linalg.norm(ev.gradient(np.ones(p.n), CONSISTENT[0]), axis=1) * p.h) <= 1e-11
    assert np.linalg.norm((p.volumes[:, None] * dc).sum(axis=0)) <= 1e-13 * (p.volumes[:, None] * np.abs(dc)).sum()
    rep = ev.info(CONSISTENT[0]).row_sum
    assert rep.residual <= 1e-12 and 0 < rep.iterations < 500


def test_weakly_consistent_where_the_sum_forms_diverge():
    # 2-D, 0.2 dx jitter, n = 16, 32, 64 at h = 1.3 dx (measured: pointwise order 0.20 against -1.06 for
    # conservative; weak order 1.22 against 0.90, weak error 1.8 % against 3.8 % on the finest set)
    cons, = verify_operator("conservative", sets=("jittered",), dims=(2,))
    row, = verify_operator("lacome_consistent", sets=("jittered",), dims=(2,))
    assert cons.order < -0.9 and row.order > 0.1  # the sum form diverges, the consistent one does not
    assert row.errors[-1] < 0.1 * cons.errors[-1]
    assert row.weak_order > 1.1 and row.weak_errors[-1] < 0.6 * cons.weak_errors[-1]
    assert all(v in ("ok", "holds", "violated") for v in row.checks.values()) and row.checks["exact_constant"] == "ok"


def test_truncated_rows_are_left_free_and_keep_the_duality():
    # a block with free edges: the truncated rows keep q = 0 (no consistent operator conserves on a bounded set
    # without boundary terms), the operator stays antisymmetric, so the adjoint identity still holds to round-off
    row, = verify_operator("lacome_consistent", sets=("truncated",), dims=(2,), levels=1)
    assert row.duality <= 1e-14 and row.conservation <= 1e-14
    assert row.checks["exact_constant"] == "violated"  # declared for closed sets only: not a failure here
    p = make_set("truncated", 16, 2, seed=1)
    ev = warp_sph.Evaluator(p)
    d1 = np.linalg.norm(ev.gradient(np.ones(p.n), "lacome_consistent"), axis=1) * p.h
    r = np.linalg.norm(ref.separations(p.positions, p.box, p.periodic), axis=2)
    shepard = (p.volumes[None, :] * ref.W("wendland_c2", 2, r, p.h[:, None])).sum(axis=1)
    assert np.max(d1[shepard >= 0.999]) <= 1e-11  # rows with a complete support are solved
    assert np.max(d1[shepard < 0.8]) > 1e-3  # the free rows keep the sum form's residual


def test_a_solve_that_does_not_converge_says_so():
    p = make_set("jittered", 16, 2, seed=2)
    ev = warp_sph.Evaluator(p, row_sum_maxiter=3)
    with pytest.raises(ConvergenceError, match="did not converge.*after 3 CG iterations.*raise row_sum_maxiter"):
        ev.gradient(np.ones(p.n), "lacome_consistent")


def test_stoker_on_disordered_particles_converges():
    # 30 % jitter, smoothing lengths +-30 %, order 2 (measured h_l1: conservative 7.2e-2 -> 9.5e-2, diverging;
    # lacome_consistent 3.7e-3 -> 2.0e-3)
    kw = dict(jitter=0.3, h_variation=0.3, order=2)
    e = [warp_sph.simulate("stoker", operators={"flux": "lacome_consistent"}, dx=dx, **kw).errors["h_l1"]
         for dx in (0.05, 0.025)]
    c = warp_sph.simulate("stoker", operators={"flux": "conservative"}, dx=0.025, **kw).errors["h_l1"]
    assert e[1] < 0.7 * e[0] and e[0] < 5e-3
    assert c > 10 * e[1]


CONSISTENT_PAIR = {"divergence": "lacome_consistent_strong", "pressure_gradient": "lacome_consistent"}


def test_wcsph_with_the_consistent_pair():
    # Taylor-Green dx = 1/16, t = 0.3 (161 steps, 20 warm CG iterations per right-hand side): measured velocity_l1
    # 0.057 against 0.127 for the default pair, rows held to 2.5e-14
    r = warp_sph.simulate("taylor_green", operators=CONSISTENT_PAIR, dx=1 / 16, t_end=0.3)
    assert r.status == "ok"
    assert r.diagnostics["row_sum_residual"].max() < 1e-10
    assert r.errors["velocity_l1"] < 0.08
    # antisymmetric pair gradient in a closed periodic box: momentum at round-off for any q
    r = warp_sph.simulate("taylor_green", operators=CONSISTENT_PAIR, dx=1 / 16, t_end=0.05, jitter=0.1, alpha=0.05)
    scale = np.sum(r.fields["mass"])
    for k in ("momentum_x", "momentum_y"):
        assert np.ptp(r.diagnostics[k]) <= 1e-14 * scale


def test_mixed_row_sum_pairings_are_refused():
    with pytest.raises(warp_sph.InputError, match="lacome_consistent"):
        warp_sph.simulate("taylor_green", operators={"divergence": "lacome_consistent_strong",
                                                     "pressure_gradient": "renormalised_conservative"}, dx=1 / 8)


def test_a_row_sum_that_falls_behind_fails_the_run():
    # one warm CG iteration per right-hand side cannot hold 1e-12 on moving jittered particles (measured 2.6e-4
    # after the first step): the run stops with the field and the parameter to raise
    r = warp_sph.simulate("taylor_green", operators=CONSISTENT_PAIR, dx=1 / 16, t_end=0.1, jitter=0.2,
                          row_sum_iterations=1, row_sum_tol=1e-12)
    assert r.status == "failed" and r.failure["field"] == "row-sum correction"
    assert "row_sum_iterations" in r.failure["reason"] and r.failure["value"] > 1e-12


@pytest.mark.parametrize("pair", [CONSISTENT_PAIR, {"divergence": "consistent_linear_strong",
                                                    "pressure_gradient": "consistent_linear"}])
def test_a_float32_run_starts_its_row_sum_at_a_float32_tolerance(pair):
    # the set-up solve asked 1e-10 of float32 whatever the dtype: on the Taylor-Green lattice (row sums zero to
    # ~1e-7) the CG iterated on round-off, |q| grew to 3e7 and the run raised ConvergenceError before its first step
    r = warp_sph.simulate("taylor_green", operators=pair, dx=0.02, dtype="float32", max_steps=2)
    assert r.status == "ok" and r.diagnostics["row_sum_residual"][-1] < 1e-3
