"""The plugin mechanism (entry points, outside operators), the kernel factory (memoised, one variant per
key, unused terms compiled out, no backward pass) and the core's independence from plugin names."""

import importlib.metadata
import pathlib
from typing import Any

import numpy as np
import pytest
import warp as wp

import warp_sph
from warp_sph.ops.passes import gradient_kernel
from warp_sph.base.launch import generated_source
from warp_sph.ops.spec import ENTRY_POINT_GROUP, operator_source

SEVEN = {"raw", "classic", "conservative", "renormalised", "renormalised_conservative", "lacome_strong", "lacome"}


def test_builtin_operators_come_from_entry_points():
    eps = {ep.name: ep.value for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)}
    assert SEVEN <= set(eps)
    assert SEVEN <= set(warp_sph.operator_names())
    for name in SEVEN:
        assert operator_source(name).startswith("entry point warp_sph_operators.")


def test_declared_properties():
    info = warp_sph.operator_info
    assert info("classic").adjoint == "conservative" and info("conservative").adjoint == "classic"
    assert info("renormalised").adjoint == "renormalised_conservative"
    assert info("lacome").adjoint == "lacome_strong" and info("lacome_strong").adjoint == "lacome"
    assert info("raw").adjoint == "raw"
    assert info("renormalised").exact_linear and info("renormalised").needs_correction
    assert info("lacome").conservative and info("lacome").needs_grad_h and not info("lacome").exact_constant
    assert info("classic").exact_constant and not info("classic").conservative
    for name in SEVEN:
        adj = info(name).adjoint
        if adj:
            assert info(adj).adjoint == name
            # an operator and its adjoint: one is exact for constants iff the other is conservative
            assert info(name).exact_constant == info(adj).conservative


def test_core_never_imports_a_plugin_by_name():
    core = pathlib.Path(warp_sph.__file__).parent
    plugin_modules = ["warp_sph_operators"] + [f"operators.{n}" for n in SEVEN]
    for src in core.glob("*.py"):
        text = src.read_text()
        for mod in plugin_modules:
            assert mod not in text, f"{src.name} mentions {mod}"


@wp.func
def _symmetric_pair(fi: Any, fj: Any, p: Any):
    # renormalised symmetric (SPH-ALE style): (f_i + f_j) (B_i + B_j)/2 gradW_ij (docs/theory.md §2.2)
    return (fi + fj) * ((type(fi)(0.5) * (p.B_i + p.B_j)) * p.g_ij)


def test_outside_operator_works_like_a_builtin():
    spec = warp_sph.OperatorSpec(
        name="test_renormalised_symmetric", pair=_symmetric_pair, summary="test plugin",
        formula="sum_j w_j (f_i + f_j) (B_i + B_j)/2 gradW_ij", exact_constant=False, exact_linear=False,
        conservative=True, adjoint=None)
    warp_sph.register_operator(spec)
    try:
        assert "test_renormalised_symmetric" in warp_sph.operator_names()
        p = warp_sph.jittered_lattice(12, 2)
        f = np.random.default_rng(0).standard_normal(p.n)
        D = warp_sph.gradient(p, f, "test_renormalised_symmetric")
        w = p.volumes
        assert np.linalg.norm((w[:, None] * D).sum(0)) <= 1e-12 * (w * np.linalg.norm(D, axis=1)).sum()
        # equals the mean of the two registered renormalised adjoint terms built by hand
        ev = warp_sph.Evaluator(p)
        B = ev.to_user(ev.correction()[0].numpy())[:, :2, :2]  # device arrays are in slot order
        i, j = ev.pairs()
        from reference import _pair_gradients

        g = _pair_gradients("wendland_c2", p.positions, p.h, None, p.box, p.periodic, "mean_h")[i, j]
        term = (w[j] * (f[i] + f[j]))[:, None] * np.einsum("kab,kb->ka", 0.5 * (B[i] + B[j]), g)
        want = np.zeros_like(D)
        np.add.at(want, i, term)
        np.testing.assert_allclose(D, want, rtol=0, atol=1e-11 * np.abs(want).max())
        rows = warp_sph.verify("test_renormalised_symmetric", dims=(2,), levels=2).rows
        assert all(r.checks["conservative"] == "ok" for r in rows)
    finally:
        warp_sph.unregister_operator("test_renormalised_symmetric")
    assert "test_renormalised_symmetric" not in warp_sph.operator_names()


def test_registration_refuses_bad_specs():
    with pytest.raises(warp_sph.InputError, match="already registered"):
        warp_sph.register_operator(warp_sph.OperatorSpec(
            name="classic", pair=_symmetric_pair, summary="", formula="", exact_constant=True,
            exact_linear=False, conservative=False, adjoint=None))
    with pytest.raises(warp_sph.InputError, match="needs_grad_h"):
        warp_sph.OperatorSpec(name="x", pair=_symmetric_pair, summary="", formula="", exact_constant=True,
                              exact_linear=False, conservative=False, adjoint=None, needs_grad_h=True)
    with pytest.raises(warp_sph.InputError, match="implies exact for constants"):
        warp_sph.OperatorSpec(name="y", pair=_symmetric_pair, summary="", formula="", exact_constant=False,
                              exact_linear=True, conservative=False, adjoint=None)


def test_factory_memoises_one_kernel_per_variant(cpu_only):
    a = gradient_kernel("classic", "wendland_c2", 2, (True, True), "float64")
    b = gradient_kernel("classic", "wendland_c2", 2, (True, True), "float64")
    c = gradient_kernel("classic", "wendland_c2", 2, (True, True), "float32")
    d = gradient_kernel("classic", "cubic", 2, (True, True), "float64")
    assert a is b and a is not c and a is not d
    assert a.module is not c.module  # one content-addressed module per variant
    assert a.kernel.options["enable_backward"] is False
    assert "cpu_kernel_backward" not in generated_source(a)
    diff = gradient_kernel("classic", "wendland_c2", 1, (False,), "float64", differentiable=True)
    assert diff is not gradient_kernel("classic", "wendland_c2", 1, (False,), "float64")
    assert "cpu_kernel_backward" in generated_source(diff)


def test_unused_terms_are_compiled_out(cpu_only):
    src = generated_source
    classic = src(gradient_kernel("classic", "wendland_c2", 2, (True, True), "float64"))
    lacome = src(gradient_kernel("lacome", "wendland_c2", 2, (True, True), "float64"))
    lacome_no_gh = src(gradient_kernel("lacome", "wendland_c2", 2, (True, True), "float64",
                                               with_grad_h=False))
    bounded = src(gradient_kernel("classic", "wendland_c2", 2, (False, False), "float64"))
    mixed = src(gradient_kernel("classic", "wendland_c2", 3, (True, False, False), "float64"))
    # the dW/dh (grad h) term exists only where an operator asks for it
    assert "dWdh" not in classic and "dWdh" in lacome and "dWdh" not in lacome_no_gh
    # the minimum image exists on periodic axes only
    assert "wp::round" in classic and "wp::round" not in bounded
    assert mixed.count("wp::round") < classic.count("wp::round")
    # no correction matrix is read by operators that do not need it
    renorm = src(gradient_kernel("renormalised", "wendland_c2", 2, (True, True), "float64"))
    assert renorm.count("var_B") > classic.count("var_B")


@pytest.mark.parametrize("case", warp_sph.case_names())
def test_every_case_reports_exactly_its_declared_errors_and_measures(case):
    spec = warp_sph.get_case(case)
    kw = {"dx": 1 / 16} if spec.scheme == "gradient" else {"max_steps": 3}
    r = warp_sph.simulate(case, **kw)
    assert r.status == "ok"
    assert set(r.errors) == set(spec.error_names) and set(r.measures) == set(spec.measure_names)
    assert spec.primary_error in spec.error_names


def test_a_case_reporting_an_undeclared_name_is_caught():
    base = warp_sph.get_case("stoker")
    import dataclasses

    bad = dataclasses.replace(base, name="test_misdeclared_stoker",
                              errors=lambda r, p: dict(base.errors(r, p), extra=1.0))
    warp_sph.register_case(bad)
    try:
        with pytest.raises(RuntimeError, match="declares errors"):
            warp_sph.simulate("test_misdeclared_stoker", max_steps=2)
    finally:
        warp_sph.unregister_case("test_misdeclared_stoker")


@wp.func
def _one_sided_flux(p: Any):
    return p.B_i * p.g_ij  # not antisymmetric: B_i g_ij != -B_j g_ji where B_i != B_j


def test_flux_pair_antisymmetry_is_verified():
    spec = warp_sph.OperatorSpec(
        name="test_one_sided_flux", pair=warp_sph.operator_info("renormalised_conservative").pair, summary="test",
        formula="", exact_constant=False, exact_linear=False, conservative=True, adjoint=None,
        flux_pair=_one_sided_flux)
    warp_sph.register_operator(spec)
    try:
        rows = warp_sph.verify("test_one_sided_flux", sets=("jittered", "lattice"), dims=(2,), levels=2).rows
        checks = {r.set: r.checks["flux_pair"] for r in rows}
        assert checks == {"jittered": "FAIL", "lattice": "ok"}  # B_i = B_j on the periodic lattice
        for name in ("conservative", "renormalised_conservative", "lacome"):
            assert all(r.checks["flux_pair"] == "ok" for r in warp_sph.verify(name, sets=("jittered", "graded"),
                                                                                dims=(1, 2), levels=2).rows)
    finally:
        warp_sph.unregister_operator("test_one_sided_flux")


def test_a_contradicting_declaration_is_refused():
    with pytest.raises(warp_sph.InputError, match="declares needs_reverse=False but its pair term reads p.g_ji"):
        warp_sph.OperatorSpec(name="test_bad_reverse", pair=warp_sph.operator_info("lacome").pair, summary="",
                              formula="", exact_constant=False, exact_linear=False, conservative=True, adjoint=None,
                              pair_gradient="own_h", needs_reverse=False)
    with pytest.raises(warp_sph.InputError, match="which the pair context does not have"):
        warp_sph.OperatorSpec(name="test_bad_field", pair=_reads_unknown, summary="", formula="",
                              exact_constant=False, exact_linear=False, conservative=False, adjoint=None)


@wp.func
def _reads_unknown(fi: Any, fj: Any, p: Any):
    return (fj - fi) * p.grad_W
