"""Every operator against the independent numpy O(N^2) implementation, and every declared property
(duality with the declared adjoint, conservation, exactness) to round-off on random clouds drawn
with hypothesis: 1/2/3-D, periodic and bounded, uniform and variable h, given or estimated grad h.
The expected failures hold too."""

import warnings

import numpy as np
import pytest
import reference as ref
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import warp_sph
from warp_sph import ConvergenceError
from warp_sph.particles import make_set

OPS = ["raw", "classic", "conservative", "renormalised", "renormalised_conservative", "lacome_strong", "lacome",
       "lacome_consistent", "lacome_consistent_strong"]
#: operators whose pair gradient comes out of an iterative solve: compared to the reference's direct solve at the
#: solve's tolerance (row residual 1e-13; q is then accurate to ~1e-13 times the condition number of the graph
#: Laplacian)
SOLVED = {"lacome_consistent": 1e-8, "lacome_consistent_strong": 1e-8}
R = 2.0  # wendland_c2


@st.composite
def clouds(draw, periodic=None):
    dim = draw(st.integers(1, 3))
    per = draw(st.booleans()) if periodic is None else periodic
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    n = {1: draw(st.integers(16, 40)), 2: draw(st.integers(40, 100)), 3: draw(st.integers(80, 160))}[dim]
    lattice_like = draw(st.booleans())
    spacing = 1.0 / n ** (1.0 / dim)
    if lattice_like:  # jittered lattice with a random count per axis
        m = max(2, int(round(n ** (1.0 / dim))))
        g = (np.stack(np.meshgrid(*[np.arange(m)] * dim, indexing="ij"), -1).reshape(-1, dim) + 0.5) / m
        x = g + rng.uniform(-0.3, 0.3, g.shape) / m
        spacing = 1.0 / m
    else:
        x = rng.uniform(0.0, 1.0, (n, dim))
    if per:
        x = np.mod(x, 1.0)
    nn = len(x)
    hf = draw(st.floats(1.2, 1.8))
    var = draw(st.floats(0.0, 0.35))
    h = hf * spacing * (1.0 + var * rng.uniform(-1, 1, nn))
    if per:
        h = np.minimum(h, 0.49 / R)
    w = spacing**dim * rng.uniform(0.7, 1.3, nn)
    grad_h = rng.uniform(-0.3, 0.3, (nn, dim)) if draw(st.booleans()) else None
    return warp_sph.Particles(x, w, h, grad_h=grad_h, box=[[0.0, 1.0]] * dim, periodic=per)


def _declared(op, prop, p):
    """Whether an operator declares a property for this set (some hold on closed sets only: periodic here)."""
    spec = warp_sph.operator_info(op)
    return getattr(spec, prop) and (all(p.periodic) or prop not in spec.closed_sets_only)


def _stalled(err, op):
    """A row-sum operator's solve refused a random set because it stalled at its round-off floor (random 1-D sets
    with gaps need corrections |q| ~ 500: CG stalls at ~1.5e-12 against the default 1e-12): a refusal with its
    message is the library's answer there (test_row_sum_stall_is_refused_with_the_fix), so the properties are
    checked where the solve succeeds. Any other failure is one."""
    assert warp_sph.operator_info(op).needs_row_sum and "stalled" in str(err), (op, str(err))


#: a 1-D set hypothesis found (rounded to 4 digits): gaps wider than some supports, so the row-sum correction of
#: lacome_consistent needs |q| ~ 500 and CG stalls at a residual of 1.47e-12 in float64
GAPPED_1D = (
    [0.0473, 0.1062, 0.1158, 0.1193, 0.1257, 0.1771, 0.1885, 0.2354, 0.247, 0.2558, 0.2618, 0.2669, 0.2737, 0.3357,
     0.3427, 0.407, 0.4073, 0.5281, 0.529, 0.5493, 0.5563, 0.6, 0.6002, 0.6218, 0.6278, 0.6507, 0.6573, 0.668, 0.6928,
     0.7097, 0.7255, 0.8637, 0.8788, 0.9659],
    [0.032, 0.0282, 0.0375, 0.034, 0.0319, 0.0368, 0.0373, 0.0253, 0.0314, 0.0379, 0.0323, 0.0283, 0.022, 0.0265,
     0.0251, 0.0306, 0.0283, 0.0279, 0.0372, 0.0274, 0.0261, 0.0275, 0.022, 0.025, 0.0212, 0.0294, 0.0373, 0.0365,
     0.0349, 0.0359, 0.0347, 0.0232, 0.0249, 0.0283],
    [0.0354, 0.0431, 0.0385, 0.0283, 0.0395, 0.0438, 0.0381, 0.0237, 0.0364, 0.0462, 0.0446, 0.0352, 0.0286, 0.0327,
     0.0437, 0.0294, 0.0302, 0.0439, 0.0327, 0.045, 0.0465, 0.0344, 0.0239, 0.0474, 0.0242, 0.0319, 0.0342, 0.0404,
     0.0418, 0.0481, 0.0476, 0.03, 0.04, 0.033])


def test_row_sum_stall_at_round_off_is_reported_and_far_above_is_refused():
    """Where CG cannot reach the tolerance (its round-off floor is above it), the solve stops as stalled within a
    few hundred iterations (not after row_sum_maxiter). Within 100 times the tolerance and under the floor of its
    correction that is the attainable accuracy of the set in its precision: reported (stalled, the residual, usable),
    not refused (issue 37: no refusal of a valid set; a float32 4 M set stalled at 6.7e-5 against 1e-5). Asked for
    far less than the floor, the refusal says the residual it reached, why, and the tolerance that works."""
    x, w, h = (np.array(a) for a in GAPPED_1D)
    p = warp_sph.Particles(x, w, h, box=[[0.0, 1.0]], periodic=False)
    q, rep = warp_sph.Evaluator(p).row_sum("lacome_consistent")
    assert rep.stalled and not rep.converged and rep.usable and 1e-12 < rep.residual <= min(rep.floor, 1e-10)
    assert rep.iterations < 1000 and rep.q_max > 100
    with pytest.raises(ConvergenceError, match=r"stalled at residual 1\.\d+e-12 after \d+ CG iterations.*"
                                               r"round-off floor.*pass a row_sum_tol above 1\.5e-12") as e:
        warp_sph.Evaluator(p, row_sum_tol=1e-15).row_sum("lacome_consistent")
    assert int(str(e.value).split(" after ")[1].split()[0]) < 1000
    q, rep = warp_sph.Evaluator(p, row_sum_tol=2e-12).row_sum("lacome_consistent")
    assert rep.converged and not rep.stalled and rep.residual <= 2e-12 and rep.q_max > 100


def _ref_grad_h(p):
    if p.grad_h is not None:
        return p.grad_h
    return ref.gradient("renormalised", "wendland_c2", p.positions, p.volumes, p.h, p.h, p.box, p.periodic)


@settings(max_examples=30, deadline=None)
@given(p=clouds())
def test_agrees_with_numpy_reference(p):
    ev = warp_sph.Evaluator(p)
    rng = np.random.default_rng(p.n)
    f = rng.standard_normal(p.n)
    gh = _ref_grad_h(p)
    for op in OPS:
        try:
            got = ev.gradient(f, op)
        except ConvergenceError as e:
            _stalled(e, op)
            continue
        want = ref.gradient(op, "wendland_c2", p.positions, p.volumes, p.h, f, p.box, p.periodic, grad_h=gh)
        scale = np.abs(want).max() + 1e-300
        assert np.max(np.abs(got - want)) <= SOLVED.get(op, 1e-11) * scale, op
    _, fb_ref = ref.correction("wendland_c2", p.positions, p.volumes, p.h, None, p.box, p.periodic)
    assert np.array_equal(ev.fallback_mask(), fb_ref)


def _inner_defect(ev, op, adj, f, g):
    Df, Dsg = ev.gradient(f, op), ev.gradient(g, adj)
    w = ev.particles.volumes
    left = (w[:, None] * Df * g[:, None]).sum(0)
    right = (w[:, None] * Dsg * f[:, None]).sum(0)
    scale = (w[:, None] * np.abs(Df * g[:, None])).sum()
    return np.abs(left + right).sum() / scale


@settings(max_examples=30, deadline=None)
@given(p=clouds())
def test_duality_with_declared_adjoint(p):
    ev = warp_sph.Evaluator(p)
    rng = np.random.default_rng(p.n + 1)
    f, g = rng.standard_normal(p.n), rng.standard_normal(p.n)
    for op in OPS:
        adj = warp_sph.operator_info(op).adjoint
        if adj is None:
            continue
        assert warp_sph.operator_info(adj).adjoint == op
        solved = warp_sph.operator_info(op).needs_row_sum or warp_sph.operator_info(adj).needs_row_sum
        bound = 10 * ev.row_sum_tol if solved else 1e-12  # (a row-sum pair is dual as far as its sums are solved)
        assert _inner_defect(ev, op, adj, f, g) <= bound, op


@settings(max_examples=30, deadline=None)
@given(p=clouds())
def test_conservation_of_conservative_operators(p):
    ev = warp_sph.Evaluator(p)
    f = np.random.default_rng(p.n + 2).standard_normal(p.n)
    w = p.volumes
    for op in OPS:
        if not _declared(op, "conservative", p):
            continue
        try:
            D = ev.gradient(f, op)
        except ConvergenceError as e:
            _stalled(e, op)  # the strong form's conservation needs the solved row sums
            continue
        defect = np.linalg.norm((w[:, None] * D).sum(0)) / (w * np.linalg.norm(D, axis=1)).sum()
        # a row-sum corrected operator (lacome_consistent_strong) is conservative as far as its row sums are solved:
        # to the solve's tolerance on max |rho_i| h_i, times a factor of order one (measured 1.24e-12 at
        # row_sum_tol 1e-12 on a 29-particle periodic cloud: a fresh clone's CI drew it)
        bound = 10 * ev.row_sum_tol if warp_sph.operator_info(op).needs_row_sum else 1e-12
        assert defect <= bound, op


@settings(max_examples=30, deadline=None)
@given(p=clouds(periodic=False))
def test_exactness_for_constants_and_linear_fields(p):
    ev = warp_sph.Evaluator(p)
    rng = np.random.default_rng(p.n + 3)
    a = rng.uniform(-2, 2, p.dim)
    lin = p.positions @ a + 0.3
    fallback = ev.fallback_mask()
    assume(fallback.mean() < 0.5)  # only clouds dense enough for the linear check to mean something
    for op in OPS:
        spec = warp_sph.operator_info(op)
        if _declared(op, "exact_constant", p):
            assert np.max(np.linalg.norm(ev.gradient(np.full(p.n, 2.5), op), axis=1) * p.h) <= 1e-10, op
        if spec.exact_linear:
            err = np.linalg.norm(ev.gradient(lin, op) - a, axis=1)[~fallback]
            assert np.max(err) <= 1e-10 * np.linalg.norm(a), op


def _zero_order(p, op):
    return np.max(np.linalg.norm(warp_sph.gradient(p, np.ones(p.n), op), axis=1) * p.h)


def _conservation(p, op, seed=0):
    f = np.random.default_rng(seed).standard_normal(p.n)
    D = warp_sph.gradient(p, f, op)
    w = p.volumes
    return np.linalg.norm((w[:, None] * D).sum(0)) / (w * np.linalg.norm(D, axis=1)).sum()


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_expected_failures(dim):
    n = {1: 40, 2: 16, 3: 10}[dim]
    jit = make_set("jittered", n, dim)
    trunc = make_set("truncated", n, dim)
    graded = make_set("graded", n, dim)
    assert _zero_order(jit, "conservative") > 1e-2  # sum form: residual 2 f M0 on disorder
    assert _zero_order(trunc, "renormalised_conservative") > 1e-2
    assert _zero_order(graded, "lacome") > 1e-4  # weak form: residual from h_i != h_j
    assert _zero_order(trunc, "raw") > 1e-2
    assert _conservation(jit, "classic") > 1e-3  # difference form is not conservative
    assert _conservation(trunc, "renormalised") > 1e-3
    assert _conservation(graded, "lacome_strong") > 1e-5
    # classic is not linearly exact at a truncated support, renormalised is
    a = np.array([1.0, -0.5, 0.25])[:dim]
    lin = trunc.positions @ a
    assert np.max(np.abs(warp_sph.gradient(trunc, lin, "classic") - a)) > 0.1
    assert np.max(np.abs(warp_sph.gradient(trunc, lin, "renormalised") - a)) < 1e-10


@pytest.mark.parametrize("kind", ["lattice", "jittered"])
def test_lacome_reduces_to_the_constant_h_pair(kind):
    p = make_set(kind, 16, 2)  # constant h: grad h = 0 exactly (estimated by the difference form)
    f = np.random.default_rng(4).standard_normal(p.n)
    ev = warp_sph.Evaluator(p)
    np.testing.assert_allclose(ev.gradient(f, "lacome"), ev.gradient(f, "conservative"), rtol=0, atol=1e-12)
    np.testing.assert_allclose(ev.gradient(f, "lacome_strong"), ev.gradient(f, "classic"), rtol=0, atol=1e-12)


def test_vector_values_and_shapes():
    p = make_set("jittered", 12, 2)
    ev = warp_sph.Evaluator(p)
    v = np.random.default_rng(5).standard_normal((p.n, 3))
    for op in ("classic", "renormalised_conservative", "lacome"):
        G = ev.gradient(v, op)
        assert G.shape == (p.n, 3, 2)
        for c in range(3):
            np.testing.assert_allclose(G[:, c, :], ev.gradient(v[:, c], op), rtol=0, atol=1e-13)


def test_float32_close_to_float64():
    p = make_set("graded", 16, 2)
    f = np.sin(4 * p.positions[:, 0]) + p.positions[:, 1]
    for op in ("classic", "renormalised", "lacome"):
        a = warp_sph.gradient(p, f, op, dtype="float32")
        b = warp_sph.gradient(p, f, op, dtype="float64")
        assert np.max(np.abs(a - b)) <= 1e-4 * np.abs(b).max(), op


def test_correction_fallback_is_reported():
    x = np.array([[0.0, 0.0], [0.1, 0.0], [0.2, 0.0], [5.0, 5.0]])  # collinear trio and an isolated particle
    p = warp_sph.Particles(x, 0.01, 0.1)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        g, info = warp_sph.gradient(p, np.arange(4.0), "renormalised", return_info=True)
    assert info.fallbacks == 4
    assert any("4 of 4 particles" in str(c.message) for c in caught)
    assert np.all(np.isfinite(g))


def test_grad_h_source_is_reported():
    p = make_set("graded", 16, 2)
    _, info = warp_sph.gradient(p, p.h, "lacome", return_info=True)
    assert info.grad_h == "estimated (renormalised)"
    q = warp_sph.graded_lattice(16, 2, exact_grad_h=True)
    _, info = warp_sph.gradient(q, q.h, "lacome_strong", return_info=True)
    assert info.grad_h == "given"
    _, info = warp_sph.gradient(q, q.h, "classic", return_info=True)
    assert info.grad_h == "not used"


def test_estimated_grad_h_matches_the_analytic_one():
    p = warp_sph.graded_lattice(32, 2, ratio=1.5, exact_grad_h=True)
    ev = warp_sph.Evaluator(p.replace(grad_h=None))
    est = ev.to_user(ev.grad_h().numpy())[:, :2]
    assert np.max(np.abs(est - p.grad_h)) < 0.02 * np.abs(p.grad_h).max()


def test_cpu_launch_split_over_threads_is_bit_identical(monkeypatch):
    from warp_sph.base import launch

    p = make_set("jittered", 64, 2)  # 4096 particles: above the split threshold
    assert p.n >= launch.SPLIT_MIN
    f = np.random.default_rng(7).standard_normal(p.n)
    ev = warp_sph.Evaluator(p)
    monkeypatch.setenv("WARP_SPH_THREADS", "1")
    one = {op: ev.gradient(f, op) for op in ("classic", "renormalised", "lacome")}
    monkeypatch.setenv("WARP_SPH_THREADS", "3")
    for op, g in one.items():
        assert np.array_equal(ev.gradient(f, op), g), op
    i1, j1 = ev.pairs()
    monkeypatch.setenv("WARP_SPH_THREADS", "1")
    i2, j2 = ev.pairs()
    assert np.array_equal(i1, i2) and np.array_equal(j1, j2)
