"""The first-moment corrected operator (consistent_linear, docs/theory.md §2.7): antisymmetric with zero rows to
round-off and first moments corrected in regularised least squares (warp_sph.rowsum, stage 1), the sum and
difference forms one operator, and what it buys the shallow-water scheme on sets whose smoothing lengths vary per
particle (the floor of docs/validation.md §1.2-1.3). CPU, float64; tolerances with the measurements behind them."""

import numpy as np
import pytest
import reference as ref

import warp_sph
from warp_sph import InputError
from warp_sph.tools.verify import verify_operator
from warp_sph.particles import make_set

LINEAR = ("consistent_linear", "consistent_linear_strong")


def varied(dim, n, seed=3):
    # jittered periodic set with smoothing lengths varying by +-30 % per particle (the sets of issue 20)
    p = make_set("jittered", n, dim, seed=seed)
    rng = np.random.default_rng(dim)
    return warp_sph.Particles(p.positions, p.volumes, p.h * (1 + 0.3 * rng.uniform(-1, 1, p.n)), box=p.box,
                              periodic=p.periodic)


def moment_error(ev, p, op):
    """RMS over the particles of |sum_j w_j A_ij x_ji^T - I| (Frobenius), from the operator's own pair gradients."""
    i, j, A = ev.flux_pairs(op)
    xji = -ref.separations(p.positions, p.box, p.periodic)[i, j]
    M = np.zeros((p.n, p.dim, p.dim))
    np.add.at(M, i, p.volumes[j][:, None, None] * A[:, :, None] * xji[:, None, :])
    e = np.linalg.norm(M - np.eye(p.dim), axis=(1, 2))
    return float(np.sqrt(np.mean(e * e))), i, j, A


@pytest.mark.parametrize("dim,n", [(1, 64), (2, 24)])
def test_rows_vanish_and_the_moments_are_corrected(dim, n):
    # measured (dim 1 / 2): moment RMS 0.023 / 0.024 against 0.125 / 0.144 for lacome_consistent (rows only);
    # pointwise error of grad sin(2 pi x) 0.021 / 0.030 against 0.088 / 0.076
    p = varied(dim, n)
    ev = warp_sph.Evaluator(p)
    x = p.positions
    f = np.sin(2 * np.pi * x[:, 0])
    exact = np.zeros((p.n, dim))
    exact[:, 0] = 2 * np.pi * np.cos(2 * np.pi * x[:, 0])
    err = {}
    for op in ("lacome_consistent",) + LINEAR:
        g = ev.gradient(f, op)
        err[op] = np.sqrt(np.mean(np.sum((g - exact) ** 2, axis=1))) / (2 * np.pi)
    mom_lin, i, j, A = moment_error(ev, p, LINEAR[0])
    mom_row, *_ = moment_error(ev, p, "lacome_consistent")
    # antisymmetric pair by pair: A_ij = -A_ji (both orientations are in the list)
    key = {(a, b): k for k, (a, b) in enumerate(zip(i, j))}
    back = np.array([key[(b, a)] for a, b in zip(i, j)])
    assert np.max(np.abs(A + A[back])) <= 1e-13 * np.abs(A).max()
    # zero rows: exact for constants; the weak and strong forms are one operator; conservation
    d1 = ev.gradient(np.ones(p.n), LINEAR[0])
    assert np.max(np.linalg.norm(d1, axis=1) * p.h) <= 1e-11
    gl, gs = ev.gradient(f, LINEAR[0]), ev.gradient(f, LINEAR[1])
    assert np.max(np.abs(gl - gs)) <= 1e-10 * np.abs(gl).max()
    assert np.linalg.norm((p.volumes[:, None] * gl).sum(axis=0)) <= 1e-13 * (p.volumes[:, None] * np.abs(gl)).sum()
    # the moments: under 0.3 of the rows-only operator's error (measured 0.19, 0.17); the report says what is left
    rep = ev.info(LINEAR[0]).row_sum
    assert mom_lin < 0.3 * mom_row
    assert rep.moment_rms == pytest.approx(mom_lin, rel=1e-6) and rep.moment_iterations > 0
    assert rep.residual <= 1e-12
    assert err[LINEAR[0]] < 0.5 * err["lacome_consistent"]


def test_smaller_regularisation_meets_the_moments_closer():
    # 1-D, n = 128 (measured moment RMS: mu 1e-1 0.053, 1e-2 0.032, 1e-4 0.013; iterations 70 / 170 / 610)
    p = varied(1, 128)
    rms = []
    for mu in (1e-1, 1e-2, 1e-4):
        ev = warp_sph.Evaluator(p, moment_mu=mu)
        ev.gradient(np.ones(p.n), LINEAR[0])
        rms.append(ev.info(LINEAR[0]).row_sum.moment_rms)
    assert rms[0] > rms[1] > rms[2] and rms[2] < 0.5 * rms[0]


def test_declared_properties_and_duality_hold():
    row, = verify_operator(LINEAR[0], sets=("jittered",), dims=(2,), levels=1)
    assert row.duality <= 1e-13 and row.conservation <= 1e-13
    assert row.checks["exact_constant"] == "ok"


def test_what_it_cannot_do_is_refused():
    p = varied(1, 32)
    with pytest.raises(InputError, match="moment_mu must be positive"):
        warp_sph.Evaluator(p, moment_mu=0.0)
    ev = warp_sph.Evaluator(p, differentiable=True)
    with pytest.raises(InputError, match="first-moment correction is not implemented.*lacome_consistent"):
        ev.vjp(np.ones(p.n), np.ones((p.n, 1)), LINEAR[0])
    assert not warp_sph.operator_info(LINEAR[1]).differentiable and warp_sph.operator_info("lacome").differentiable
    from warp_sph import gradient_of_run

    with pytest.raises(InputError, match="consistent_linear: differentiation through the first-moment"):
        gradient_of_run("stoker", lambda s: s["depth"].sum(), steps=2, operators={"flux": LINEAR[0]}, dx=0.1)


def test_shallow_water_converges_where_the_smoothing_lengths_vary():
    # issue 20's set (30 % jitter, h +-30 % per particle), order 2, seed 0. Measured h_l1 at dx 0.05 / 0.025 /
    # 0.0125: Stoker consistent_linear 0.00320 / 0.00157 / 0.000811 (lacome_consistent 0.00370 / 0.00205 /
    # 0.00176: the floor); Ritter 0.00137 / 0.000755 / 0.000280 (0.00120 / 0.000832 / 0.000829), front 1.5 %
    kw = dict(jitter=0.3, h_variation=0.3, order=2)
    e = [warp_sph.simulate("stoker", operators={"flux": LINEAR[0]}, dx=dx, **kw).errors for dx in (0.025, 0.0125)]
    assert e[1]["h_l1"] < 0.6 * e[0]["h_l1"] and e[1]["h_l1"] < 1e-3
    assert e[1]["middle_depth_error"] < 1e-4 and e[1]["middle_velocity_error"] < 1e-4
    # Ritter at dx 0.0125 under half the rows-only operator's 0.000829 (its floor) and the front within 2 %
    r = warp_sph.simulate("ritter", operators={"flux": LINEAR[0]}, dx=0.0125, **kw).errors
    assert r["h_l1"] < 4e-4 and r["front_error"] < 0.02


def test_wcsph_runs_the_linear_pair_on_moving_particles():
    # Taylor-Green, dx 1/16, 20 % jitter, the pair's solve warm-started every step (measured velocity_l1_vector:
    # consistent_linear 0.0629, the default renormalised pair 0.0599, lacome_consistent 0.0682; before the
    # interaction pass read Q it was 0.464)
    ops = {"pressure_gradient": LINEAR[0], "divergence": LINEAR[1]}
    r = warp_sph.simulate("taylor_green", operators=ops, dx=1 / 16, jitter=0.2)
    d = warp_sph.simulate("taylor_green", dx=1 / 16, jitter=0.2)
    assert r.status == "ok" and r.errors["velocity_l1_vector"] < 1.15 * d.errors["velocity_l1_vector"]


def test_a_weak_and_strong_pair_compiles_one_set_of_solver_kernels():
    # the row-sum and moment kernels are keyed by the flux pair's owner: the partners share them (compile time)
    from warp_sph.ops import rowsum_kernels

    args = ("wendland_c2", 2, (True, True), "float64", True)
    assert rowsum_kernels.flux_owner(LINEAR[1]) == LINEAR[0] and rowsum_kernels.flux_owner("lacome") == "lacome"
    system = rowsum_kernels.system_kernel
    assert system(LINEAR[1], *args) is system(LINEAR[0], *args)
    assert system(LINEAR[1], *args, moments=True) is system(LINEAR[0], *args, moments=True)
    assert system("lacome_consistent_strong", *args) is not system(LINEAR[0], *args)
