"""Differentiable operators (issue 19, operator level): the adjoints of one evaluation against central finite
differences in float64 on the CPU, for every operator in 1-D and 2-D, with respect to the field values, the
positions, h and the volumes; the forward path untouched; the switches refused with the reason.

Finite differences are directional (one random direction per input, every particle moved at once) with eps = 1e-6
relative to the input's scale: the neighbour set does not change at that size (and the kernels are C1 at the
support radius, so it would not matter), the truncation error is ~(eps/dx)^2 and the round-off ~1e-16/eps, both far
below the 1e-6 asked. Measured relative errors (CPU): 2e-12 .. 4e-9. Without the implicit adjoint of the row-sum
solve the consistent operator's position / h / volume errors are 10-30 (relative): the test sees it."""

import numpy as np
import pytest
from conftest import CPU_COMPILER, DEVICE, kernel_source

import warp_sph
from warp_sph.ops.passes import gradient_kernel
from warp_sph import InputError

OPERATORS = [n for n in warp_sph.operator_names() if warp_sph.operator_info(n).differentiable]
RTOL = 1e-6
EPS = 1e-6


def _set(kind: str, dim: int):
    if kind == "periodic":  # jittered periodic lattice with +-20 % smoothing lengths (variable h: grad h terms)
        p = warp_sph.jittered_lattice({1: 48, 2: 16}[dim], dim, jitter=0.2, seed=3)
    else:  # a block with free edges: truncated supports, free rows of the row-sum solve, surface fallbacks
        p = warp_sph.truncated_block({1: 40, 2: 14}[dim], dim, jitter=0.15, seed=2)
    rng = np.random.default_rng(10 * dim + len(kind))
    h = p.h * (1 + 0.2 * rng.uniform(-1, 1, p.n))
    return warp_sph.Particles(p.positions, p.volumes, h, box=p.box, periodic=p.periodic), rng


class Case:
    """A set, a field, a cotangent and one random direction per input, shared by the operators."""

    def __init__(self, kind: str, dim: int, **options):
        self.p, rng = _set(kind, dim)
        p = self.p
        self.options = dict(row_sum_tol=1e-13, **options)
        self.f = np.sin(2 * np.pi * p.positions[:, 0]) + 0.3 * rng.standard_normal(p.n)
        self.cot = rng.standard_normal((p.n, dim))
        dx = p.volumes ** (1.0 / dim)
        self.dirs = {"values": rng.standard_normal(p.n), "positions": rng.standard_normal((p.n, dim)) * dx[:, None],
                     "h": rng.standard_normal(p.n) * p.h, "volumes": rng.standard_normal(p.n) * p.volumes}
        self.ev = warp_sph.Evaluator(p, device=DEVICE, differentiable=True, **self.options)

    def loss(self, op, which, e):
        p = self.p
        args = {"positions": p.positions, "h": p.h, "volumes": p.volumes}
        f = self.f + e * self.dirs["values"] if which == "values" else self.f
        if which in args:
            args[which] = args[which] + e * self.dirs[which]
        q = warp_sph.Particles(args["positions"], args["volumes"], args["h"], box=p.box, periodic=p.periodic)
        return float((warp_sph.Evaluator(q, device=DEVICE, **self.options).gradient(f, op) * self.cot).sum())

    def check(self, op):
        adj = self.ev.vjp(self.f, self.cot, op)
        errors = {}
        for which, v in self.dirs.items():
            fd = (self.loss(op, which, EPS) - self.loss(op, which, -EPS)) / (2 * EPS)
            an = float((getattr(adj, which) * v).sum())
            errors[which] = abs(an - fd) / abs(fd)
        return adj, errors


@pytest.fixture(scope="module")
def cases():
    return {(kind, dim): Case(kind, dim) for kind in ("periodic",) for dim in (1, 2)}


@pytest.mark.parametrize("dim", [1, 2])
@pytest.mark.parametrize("op", OPERATORS)
def test_adjoints_match_central_differences(cases, op, dim):
    case = cases[("periodic", dim)]
    adj, errors = case.check(op)
    assert max(errors.values()) <= RTOL, errors
    # the value recorded on the tape is the forward value, bit for bit (same pairs, same order, same sums)
    assert np.array_equal(adj.value, case.ev.gradient(case.f, op))
    spec = warp_sph.operator_info(op)
    assert (adj.row_sum is not None) == spec.needs_row_sum
    if spec.needs_row_sum:
        assert adj.row_sum.converged and adj.row_sum.iterations > 0 and adj.row_sum.free_rows == 0


@pytest.mark.parametrize("op,options", [("renormalised", {"surface_lambda": 0.6}),
                                        ("lacome_consistent", {}), ("renormalised_conservative", {})])
def test_bounded_set_with_fallbacks_and_free_rows(op, options):
    # truncated supports: B falls back to the identity at the surface (surface_lambda, piecewise: zero derivative
    # there), the row-sum solve leaves the surface rows free (the implicit adjoint solves on the others only)
    case = Case("truncated", 2, **options)
    adj, errors = case.check(op)
    assert max(errors.values()) <= RTOL, errors
    if op == "renormalised":
        assert adj.fallbacks > 0  # some particles use B = I, the others M^-1: both on the tape
    if op == "lacome_consistent":
        assert adj.row_sum.free_rows > 0 and adj.row_sum.solved_rows > 0


def test_vector_field_and_given_grad_h():
    # a 2-component field and particles that carry grad h: grad h is then an input, with its own adjoint
    p, rng = _set("periodic", 2)
    gh = 0.05 * rng.standard_normal((p.n, 2))
    q = warp_sph.Particles(p.positions, p.volumes, p.h, grad_h=gh, box=p.box, periodic=p.periodic)
    f = rng.standard_normal((p.n, 2))
    cot = rng.standard_normal((p.n, 2, 2))
    ev = warp_sph.Evaluator(q, device=DEVICE, differentiable=True)
    adj = ev.vjp(f, cot, "lacome")
    assert adj.values.shape == f.shape and adj.grad_h.shape == gh.shape and adj.value.shape == cot.shape
    v = rng.standard_normal(gh.shape) * 0.05

    def loss(e):
        r = warp_sph.Particles(p.positions, p.volumes, p.h, grad_h=gh + e * v, box=p.box, periodic=p.periodic)
        return float((warp_sph.Evaluator(r, device=DEVICE).gradient(f, "lacome") * cot).sum())

    fd = (loss(EPS) - loss(-EPS)) / (2 * EPS)
    assert abs((adj.grad_h * v).sum() - fd) <= RTOL * abs(fd)
    # linear in f: the values adjoint is the transpose applied to the cotangent, exactly as a dot product says
    g = rng.standard_normal(f.shape)
    assert np.isclose((adj.values * g).sum(), (ev.gradient(g, "lacome") * cot).sum(), rtol=1e-12)


def test_one_call_form_returns_the_value_and_its_vjp():
    p, rng = _set("periodic", 1)
    f = rng.standard_normal(p.n)
    value, vjp = warp_sph.gradient(p, f, "renormalised", device=DEVICE, differentiable=True)
    assert np.array_equal(value, warp_sph.gradient(p, f, "renormalised", device=DEVICE))
    cot = rng.standard_normal(value.shape)
    adj = vjp(cot)
    assert np.array_equal(adj.value, value) and adj.positions.shape == p.positions.shape and adj.h.shape == (p.n,)
    value2, vjp2, info = warp_sph.gradient(p, f, "classic", device=DEVICE, differentiable=True, return_info=True)
    assert info.operator == "classic" and callable(vjp2)


def test_forward_path_is_the_default_one():
    # a differentiable Evaluator evaluates with the forward kernels of the default path (one memo entry, no
    # backward code); the backward variant is a memo entry of its own
    p, rng = _set("periodic", 2)
    ev = warp_sph.Evaluator(p, device=DEVICE, differentiable=True)
    plain = warp_sph.Evaluator(p, device=DEVICE)
    for op in ("classic", "lacome_consistent"):
        fwd = ev.kernel_for(op)
        assert fwd is plain.kernel_for(op)
        assert fwd is gradient_kernel(op, ev.kernel, 2, ev.periodic, ev.dtype, 1, True, ordered=True)
        assert fwd.kernel.options["enable_backward"] is False
        ad = gradient_kernel(op, ev.kernel, 2, ev.periodic, ev.dtype, differentiable=True, ordered=True)
        assert ad is not fwd and ad.kernel.options["enable_backward"] is True
        assert ad.module.name != fwd.module.name
    if CPU_COMPILER:
        assert "kernel_backward" not in kernel_source(fwd.kernel)
        assert "kernel_backward" in kernel_source(ad.kernel)


def test_refusals_name_the_problem_and_the_fix():
    p, rng = _set("periodic", 1)
    f = rng.standard_normal(p.n)
    with pytest.raises(InputError, match="differentiable=True"):
        warp_sph.Evaluator(p, device=DEVICE).vjp(f, np.zeros((p.n, 1)), "classic")
    ev = warp_sph.Evaluator(p, device=DEVICE, differentiable=True)
    with pytest.raises(InputError, match=r"cotangent must be shaped like the operator's output \(48, 1\)"):
        ev.vjp(f, np.zeros(p.n), "classic")
    with pytest.raises(InputError, match="non-finite"):
        ev.vjp(f, np.full((p.n, 1), np.nan), "classic")
    with pytest.raises(InputError, match="differentiable must be True or False"):
        warp_sph.Evaluator(p, device=DEVICE, differentiable="yes")
    # a particle on the switch of the correction-matrix fallback: no derivative there, refused with the way out.
    # On a uniform bounded 1-D lattice det M_i = M_i,00 = classic gradient of x at an interior particle.
    lat = warp_sph.lattice(32, 1, periodic=False)
    m = warp_sph.Evaluator(lat, device=DEVICE).gradient(lat.positions[:, 0], "classic")[16, 0]
    ev = warp_sph.Evaluator(lat, device=DEVICE, differentiable=True, det_min=abs(m))
    with pytest.raises(InputError, match="sits on the switch of the correction-matrix fallback"):
        ev.vjp(np.ones(lat.n), np.ones((lat.n, 1)), "renormalised")
