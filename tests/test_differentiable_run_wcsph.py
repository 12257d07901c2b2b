"""Differentiable runs of the weakly-compressible scheme (issue 19, run level): warp_sph.gradient_of_run
on moving particles against central finite differences in float64 on the CPU, the checkpoint interval not changing
the gradient, the differentiable forward sweep equal to simulate() bit for bit, refusals.

The case: taylor_green at dx = 1/8 (64 particles, periodic), its positions jittered by 0.15 dx and the vortex's velocity
taken there (initial= overrides: on the lattice start some pairs have exactly equal velocities, so they sit on the
approaching-pair switch of the artificial viscosity whatever the positions, and central differences straddle a
kink: errors 1e-6 .. 2e-5 measured), the default operator pair with
alpha = 0.05, Antuono's diffusion (the correction matrix and the density gradient on the tape at every
evaluation) and delta+ shifting, position Verlet, dt fixed, loss terms at three steps reading x, u and rho. One
random direction per field input, eps = 1e-6 of the input's scale (1e-4 for alpha and delta, whose effect on the
loss is small enough that 1e-6 leaves the difference to round-off). Measured relative errors at dx 1/16, 8 steps
(bench-style script in docs/differentiable.md): 2e-10 .. 8e-8 for every input and operator pair tried."""

import numpy as np
import pytest
from conftest import DEVICE

import warp_sph
from warp_sph import gradient_of_run
from warp_sph import InputError
from warp_sph import build_solver

CASE = "taylor_green"
N, DT = 6, 0.004
RTOL = 1e-6
LOSS_AT = (0, 3, 6)
WRT = ("velocity", "positions", "density", "nu", "c0", "alpha", "delta", "h_factor")
SCALE = {"velocity": 1.0, "positions": 1.0 / 8, "density": 0.1}


def _params(**kw):
    return dict(dx=1.0 / 8, dtype="float64", device=DEVICE, reorder_every=0, alpha=0.05, diffusion="antuono", **kw)


class Setup:
    def __init__(self, **kw):
        self.kw = _params(**kw)
        model = build_solver(CASE, **self.kw).adjoint_model()
        d = model.defaults()
        rng = np.random.default_rng(11)
        x = d["positions"]
        xj = x + rng.uniform(-0.15, 0.15, x.shape) / 8
        a, b = 2 * np.pi * xj[:, 0], 2 * np.pi * xj[:, 1]  # the vortex at the jittered positions: no pair
        self.initial = {"positions": xj, "velocity": np.stack([-np.cos(a) * np.sin(b), np.sin(a) * np.cos(b)], 1)}
        self.defaults = dict(d, **self.initial)
        self.dirs = {k: rng.standard_normal(np.shape(d[k])) for k in SCALE}
        self.c = rng.standard_normal(x.shape)

    def loss(self, f, step):
        u, x, r = f["velocity"], f["x"], f["density"] - 1.0
        w = np.sin(2 * np.pi * x[:, 0])
        gx = np.zeros_like(x)
        gx[:, 0] = 2 * np.pi * np.cos(2 * np.pi * x[:, 0]) * u[:, 1]
        gu = u + self.c
        gu[:, 1] += w
        return (0.5 * float((u * u).sum()) + float((self.c * u).sum()) + float(w @ u[:, 1]) + 5.0 * float(r @ r),
                {"velocity": gu, "x": gx, "density": 10.0 * r})

    def run(self, wrt=(), k=None, **override):
        return gradient_of_run(CASE, self.loss, wrt=wrt, steps=N, checkpoint_every=k, dt=DT, loss_at=LOSS_AT,
                                  initial=dict(self.initial, **override), **self.kw)

    def errors(self, res):
        out = {}
        for name in WRT:
            v0 = self.defaults[name]
            if name in SCALE:
                e, v = 1e-6 * SCALE[name], self.dirs[name]
                ad = float((res.gradients[name] * v).sum())
            else:
                e, v = (1e-4 if name in ("alpha", "delta") else 1e-6) * v0, 1.0
                ad = res.gradients[name]
            fd = (self.run(**{name: v0 + e * v}).value - self.run(**{name: v0 - e * v}).value) / (2 * e)
            out[name] = abs(ad - fd) / abs(fd)
        return out


@pytest.fixture(scope="module")
def setup():
    return Setup()


def test_gradient_matches_finite_differences(setup):
    res = setup.run(WRT, k=4)
    assert res.steps == N and np.all(res.dt == DT) and res.checkpoint_every == 4
    assert 0.01 < res.switch_margin < float("inf")  # the correction matrices are recomputed, far from their switch
    err = setup.errors(res)
    assert max(err.values()) <= RTOL, err
    # every input matters (an adjoint dropped on the tape would show as a zero here)
    assert all(np.abs(res.gradients[k]).max() > 1e-6 for k in WRT), res.gradients


def test_checkpoint_interval_does_not_change_the_gradient(setup):
    a, b = setup.run(WRT, k=1), setup.run(WRT, k=N)
    assert a.value == b.value
    for name in WRT:
        np.testing.assert_allclose(a.gradients[name], b.gradients[name], rtol=1e-11, atol=1e-13, err_msg=name)
    assert a.memory["checkpoint_bytes"] == N * a.memory["state_bytes"]
    assert b.memory["window_bytes"] > 3 * a.memory["window_bytes"]


@pytest.mark.parametrize("integrator", ["verlet", "rk4"])
def test_forward_sweep_is_simulate(integrator):
    # the case's own start and the adaptive dt (chosen by the solver's clock kernels, growth limit included); the
    # differentiable run walks the grid, so simulate does too here (its default neighbour list sums the same pairs
    # in another order)
    kw = _params(integrator=integrator)
    r = gradient_of_run(CASE, lambda f, m: (0.0, {}), wrt=(), steps=5, **kw)
    s = warp_sph.simulate(CASE, max_steps=5, neighbour_skin=0.0, **kw)
    assert s.steps == 5 and r.time == s.time
    for name in ("x", "velocity", "density"):
        np.testing.assert_array_equal(r.fields[name], s.fields[name], err_msg=name)


def test_refusals(setup):
    loss = setup.loss
    with pytest.raises(InputError, match="scheme 'sph_ale' has no differentiable run"):
        gradient_of_run(CASE, loss, steps=2, dx=1.0 / 8, device=DEVICE, scheme="sph_ale")
    with pytest.raises(InputError, match="does not cover walls"):
        gradient_of_run("hydrostatic", loss, steps=2, dx=0.1, device=DEVICE)
    with pytest.raises(InputError, match="row-sum corrected operator 'lacome_consistent'"):
        gradient_of_run(CASE, loss, steps=2, dx=1.0 / 8, device=DEVICE, operators={
            "pressure_gradient": "lacome_consistent", "divergence": "lacome_consistent_strong"})
    with pytest.raises(InputError, match=r"initial\['velocity'\] must be shaped \(64, 2\)"):
        gradient_of_run(CASE, loss, steps=2, initial={"velocity": np.zeros(64)}, **setup.kw)
    with pytest.raises(InputError, match=r"initial\['c0'\] must be a finite number > 0"):
        gradient_of_run(CASE, loss, steps=2, initial={"c0": -1.0}, **setup.kw)
    with pytest.raises(InputError, match=r"dL/dvelocity at step 2 must be a finite array shaped \(64, 2\)"):
        gradient_of_run(CASE, lambda f, m: (0.0, {"velocity": np.zeros(64)}), steps=2, **setup.kw)
