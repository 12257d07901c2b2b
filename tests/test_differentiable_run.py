"""Differentiable runs of the shallow-water scheme (issue 19, run level): warp_sph.gradient_of_run
against central finite differences in float64 on the CPU, the checkpoint interval not changing the gradient, the
differentiable forward sweep equal to simulate() bit for bit, the forward kernels untouched, refusals.

The case: bump_subcritical at dx = 0.25 (100 particles, 20 % jitter, inflow and outflow ghosts) started from a
smooth, convex, everywhere-moving state (H = 2 + 0.1 (x/25)^2, q = 4.42 + 0.3 (x/25)^2): u > 0 everywhere keeps
|u| away from its kink and the outflow subcritical, and an H and q without extrema or inflection points keep the
MUSCL limiter (order 2) away from its switches at the start. dt fixed (the finite differences would otherwise see
the adaptive dt move), loss terms every few steps (gauge-like), one random direction per input, eps = 1e-6 of the
input's scale (1e-5 at order 1, 1e-7 at order 2). Measured relative errors (CPU, 30 steps): order 1 5e-11 .. 2e-9
(depth, discharge, bed, g), order 2 with the default MC limiter 6e-10 .. 2.4e-7 (eps = 1e-6 crosses one of its switches
|c| = 2|D|: errors 3e-4 .. 2e-2, the derivative of the branch taken, see docs/differentiable.md; with minmod 1e-6 was
switch-free); lacome_consistent flux, order 1: depth 1e-7, bed 1e-9, g 7e-10."""

import numpy as np
import pytest
from conftest import DEVICE

import warp_sph
from warp_sph import gradient_of_run
from warp_sph import InputError
from warp_sph import build_solver
from warp_sph_schemes.shallow_water import passes

CASE = "bump_subcritical"
N = 30
DT = 0.02
RTOL = 1e-6
EPS = {1: 1e-5, 2: 1e-7}  # by order: at order 2, 1e-6 crosses a switch of the (default) MC limiter


def _params(order=1, flux="renormalised_conservative"):
    return dict(dx=0.25, jitter=0.2, dtype="float64", device=DEVICE, order=order, operators={"flux": flux})


class Setup:
    def __init__(self, order=1, flux="renormalised_conservative"):
        self.kw = _params(order, flux)
        solver = build_solver(CASE, **self.kw)
        d = solver.adjoint_model().defaults()
        x = solver.fields()["x"]
        self.nf = x.size
        self.initial = {"depth": d["depth"] + 0.1 * (x / 25) ** 2, "discharge": 4.42 + 0.3 * (x / 25) ** 2,
                        "bed": d["bed"]}
        rng = np.random.default_rng(7)
        self.c, self.c2 = rng.standard_normal(self.nf), rng.standard_normal(self.nf)
        self.dirs = {k: rng.standard_normal(self.nf) for k in ("depth", "discharge", "bed")}
        self.loss_at = range(0, N + 1, 5)

    def loss(self, f, step):
        r = f["depth"] - 2.0
        return (float(self.c @ f["depth"] + 0.5 * r @ r + self.c2 @ f["discharge"]),
                {"depth": self.c + r, "discharge": self.c2})

    def run(self, wrt=(), k=None, g=9.81, **override):
        ini = dict(self.initial, **override)
        return gradient_of_run(CASE, self.loss, wrt=wrt, steps=N, checkpoint_every=k, dt=DT, initial=ini,
                                  loss_at=self.loss_at, g=g, **self.kw)

    def errors(self, res, eps, names=("depth", "discharge", "bed")):
        out = {}
        for name in names:
            v = self.dirs[name]
            e = eps * float(np.abs(self.initial[name]).max())
            fd = (self.run(**{name: self.initial[name] + e * v}).value -
                  self.run(**{name: self.initial[name] - e * v}).value) / (2 * e)
            out[name] = abs(float(res.gradients[name] @ v) - fd) / abs(fd)
        e = eps * 9.81
        fd = (self.run(g=9.81 + e).value - self.run(g=9.81 - e).value) / (2 * e)
        out["g"] = abs(res.gradients["g"] - fd) / abs(fd)
        return out


@pytest.fixture(scope="module")
def first():
    return Setup(1)


WRT = ("depth", "discharge", "bed", "g")


def test_gradient_matches_finite_differences_order_1(first):
    res = first.run(WRT, k=5)
    assert res.steps == N and res.checkpoint_every == 5 and np.all(res.dt == DT)
    err = first.errors(res, EPS[1])
    assert max(err.values()) <= RTOL, err
    # the bed and the depth both matter (a gradient dropped on the tape would show here)
    assert np.abs(res.gradients["bed"]).max() > 1e-3 and np.abs(res.gradients["depth"]).max() > 1e-3


def test_checkpoint_interval_does_not_change_the_gradient(first):
    runs = {k: first.run(WRT, k=k) for k in (1, 5, N)}
    ref = runs[N]
    for k, r in runs.items():
        assert r.value == ref.value
        for name in WRT:
            np.testing.assert_allclose(r.gradients[name], ref.gradients[name], rtol=1e-12, atol=1e-14,
                                       err_msg=f"checkpoint_every={k}, {name}")
    # memory: steps/k checkpoints and a window of k steps
    assert runs[1].memory["checkpoint_bytes"] == N * runs[1].memory["state_bytes"]
    assert runs[N].memory["checkpoint_bytes"] == runs[N].memory["state_bytes"]
    w = {k: r.memory["window_bytes"] for k, r in runs.items()}
    per_step = (w[N] - w[1]) / (N - 1)
    assert per_step > 0 and abs((w[5] - w[1]) / 4 - per_step) <= 0.01 * per_step, w  # linear in k


def test_gradient_matches_finite_differences_order_2():
    s = Setup(2)
    err = s.errors(s.run(WRT, k=6), EPS[2])
    assert max(err.values()) <= RTOL, err


def test_gradient_with_the_consistent_flux_operator():
    # depth and bed (the inverse problem's inputs) and g; along its random discharge direction the run sits near a
    # switch (the error grows linearly with eps, 9e-7 at eps 1e-6, 4e-6 at 1e-5: a kink inside the difference)
    s = Setup(1, "lacome_consistent")
    err = s.errors(s.run(WRT, k=10), EPS[1], names=("depth", "bed"))
    assert max(err.values()) <= RTOL, err


@pytest.mark.parametrize("order", [1, 2])
def test_forward_sweep_is_simulate(order):
    # the case's own start (q = 0) and the adaptive dt: the differentiable forward sweep reproduces simulate()
    kw = _params(order)
    ops = kw.pop("operators")
    r = gradient_of_run(CASE, lambda f, m: (0.0, {}), wrt=(), steps=12, operators=ops, **kw)
    s = warp_sph.simulate(CASE, max_steps=12, operators=ops, **kw)
    assert s.steps == 12 and r.time == s.time
    # bit-identical on the CPU; on CUDA the backward-enabled modules are compiled apart from the forward ones and
    # their floating-point contractions differ (H100, order 2: 17 of 100 depths off by <= 4e-16 relative)
    rtol = 0.0 if DEVICE == "cpu" else 2e-15
    np.testing.assert_allclose(r.fields["depth"], s.fields["depth"], rtol=rtol, atol=0.0)
    np.testing.assert_allclose(r.fields["discharge"], s.fields["discharge"], rtol=rtol, atol=rtol * np.abs(
        s.fields["discharge"]).max())


def test_forward_kernels_untouched():
    fwd = passes.flux_kernel("renormalised_conservative", "wendland_c2", "float64", False, "wb_x", "rusanov", 1,
                             False)
    ad = passes.flux_kernel("renormalised_conservative", "wendland_c2", "float64", False, "wb_x", "rusanov", 1, False,
                            differentiable=True)
    assert fwd.kernel.options.get("enable_backward") is False and not fwd.differentiable
    assert ad.kernel.options.get("enable_backward") is True and ad.differentiable
    assert fwd.module.name != ad.module.name
    assert all(k.options.get("enable_backward") is False for k in passes.elementwise_kernels("float64"))


def test_refusals(first):
    loss = first.loss
    kw = first.kw
    with pytest.raises(InputError, match="cannot differentiate with respect to"):
        gradient_of_run(CASE, loss, wrt=("viscosity",), steps=2, **kw)
    with pytest.raises(InputError, match="checkpoint_every"):
        gradient_of_run(CASE, loss, steps=4, checkpoint_every=5, **kw)
    with pytest.raises(InputError, match=r"initial\['bed'\] must be shaped \(100,\)"):
        gradient_of_run(CASE, loss, steps=2, initial={"bed": np.zeros(3)}, **kw)
    with pytest.raises(InputError, match="keyword parameters"):
        gradient_of_run(CASE, loss, steps=2, initial={"g": 9.0}, **kw)
    with pytest.raises(InputError, match="reads depth, discharge"):
        gradient_of_run(CASE, lambda f, m: (1.0, {"velocity": f["depth"]}), steps=2, **kw)
    with pytest.raises(InputError, match="loss_at must list steps"):
        gradient_of_run(CASE, loss, steps=2, loss_at=[3], **kw)
    with pytest.raises(InputError, match="fixed particles"):
        gradient_of_run("stoker", loss, steps=2, dx=0.5, lagrangian=True, device=DEVICE,
                        operators={"flux": "renormalised_conservative"})
    with pytest.raises(InputError, match="dt must be"):
        gradient_of_run(CASE, loss, steps=2, dt=-1.0, **kw)
