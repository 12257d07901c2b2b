"""Laplacian plugins (warp_sph.laplacian): registry, declared properties to round-off, the quadrature bias the
normalisation removes, the tensor normalisations (sheared lattices, disordered and truncated sets), and the
viscosity slot of the wcsph scheme (issue 11)."""

import importlib
import tomllib
from pathlib import Path

import numpy as np
import pytest

import warp_sph
from warp_sph import InputError
from warp_sph import laplacian, laplacian_info, laplacian_names, register_laplacian
from warp_sph.ops.spec import LAPLACIANS
from warp_sph.particles import Particles, jittered_lattice, lattice

#: the tensor-normalised plugins and their modules (entry points of pyproject.toml)
TENSOR = {"morris_tensor": "warp_sph_operators.morris_tensor",
          "morris_consistent": "warp_sph_operators.morris_consistent"}


@pytest.fixture(autouse=True, scope="module")
def _tensor_plugins():
    """An editable install made before the entry points were added does not list them (its metadata is read at
    install time): register them at run time then, so the suite runs either way (`pip install -e .` refreshes)."""
    for name, module in TENSOR.items():
        if name not in laplacian_names():
            register_laplacian(importlib.import_module(module).LAPLACIAN, "tests (installed metadata predates it)")
    yield


def sheared_lattice(n, dim, shift):
    """A bounded lattice whose rows (along axis 1) are offset along axis 0 by shift * dx per row: what a shear
    flow makes of a lattice. Returns the set and the mask of particles at least 0.3 from the (unsheared) faces."""
    p = lattice(n, dim, periodic=False)
    x = p.positions.copy()
    row = np.round((x[:, 1] - x[:, 1].min()) * n)
    x[:, 0] += shift * row / n
    x0 = p.positions
    inner = np.all((x0 > 0.3) & (x0 < 0.7), axis=1)
    return Particles(x, p.volumes, p.h, box=p.box, periodic=(False,) * dim), inner


def quadratics(x, rng):
    """Random quadratics q(x) = c + g.x + x^T H x / 2 and their Laplacians tr H."""
    d = x.shape[1]
    out = []
    for _ in range(3):
        H = rng.standard_normal((d, d))
        H = H + H.T
        g, c = rng.standard_normal(d), rng.standard_normal()
        out.append((c + x @ g + 0.5 * np.einsum("ia,ab,ib->i", x, H, x), float(np.trace(H))))
    return out


def test_builtin_laplacians_register_through_entry_points():

    assert {"morris", "morris_normalised", "morris_tensor", "morris_consistent"} <= set(laplacian_names())
    assert LAPLACIANS.source("morris").startswith("entry point")
    eps = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())["project"]["entry-points"]
    for name, module in TENSOR.items():
        assert eps["warp_sph.laplacians"][name] == f"{module}:LAPLACIAN"
        assert laplacian_info(name).normalised and laplacian_info(name).tensor
    with pytest.raises(InputError, match="unknown laplacian 'classic'.*morris"):
        laplacian_info("classic")


@pytest.mark.parametrize("dim,n", [(1, 64), (2, 32)])
def test_normalised_morris_is_exact_for_quadratics_on_a_lattice(dim, n):
    """L(x_a^2) = 2 on a full lattice support whatever h/dx; Morris misses it by the quadrature of its second
    moment (1.925 in 2-D at h = 1.3 dx with Wendland C2, 1.995 in 1-D)."""
    p = lattice(n, dim, periodic=False)
    x = p.positions
    inner = np.all((x > 0.3) & (x < 0.7), axis=1)
    for a in range(dim):
        f = x[:, a] ** 2
        np.testing.assert_allclose(laplacian(p, f, "morris_normalised")[inner], 2.0, rtol=0, atol=1e-11)
    got, moment = laplacian(p, x[:, 0] ** 2, "morris", return_moment=True)
    np.testing.assert_allclose(got[inner], 2.0 * moment[inner], rtol=1e-12)  # the bias is the moment
    expected = {1: 1.9954, 2: 1.9254}[dim]
    np.testing.assert_allclose(got[inner], expected, atol=5e-4)


@pytest.mark.parametrize("name", ["morris", "morris_normalised", "morris_tensor"])
def test_symmetric_conservative_and_dissipative_on_a_disordered_periodic_set(name):
    """Declared symmetric: sum_i w_i L(f)_i = 0 (momentum), <L f, g>_h = <f, L g>_h, and <L f, f>_h <= 0,
    to round-off in float64, on a 30 % jittered periodic set."""
    assert laplacian_info(name).symmetric
    p = jittered_lattice(16, 2, jitter=0.3, seed=3)
    rng = np.random.default_rng(0)
    f, g = rng.standard_normal(p.n), rng.standard_normal(p.n)
    w = p.volumes
    Lf, Lg = laplacian(p, f, name), laplacian(p, g, name)
    scale = np.sum(w * np.abs(Lf))
    assert abs(np.sum(w * Lf)) < 1e-13 * scale
    assert abs(np.sum(w * Lf * g) - np.sum(w * f * Lg)) < 1e-13 * scale * np.abs(g).max()
    assert np.sum(w * Lf * f) < 0.0


def test_tensor_normalisation_is_exact_for_quadratics_on_sheared_lattices():
    """Rows offset by s dx (a shear flow's lattice): the trace normalisation gives L(y^2) = 2 * 0.9896 at s = 1/2
    (the Poiseuille floor, docs/theory.md §2.8); the tensor one every quadratic to round-off, at every offset."""
    rng = np.random.default_rng(4)
    for shift in (0.25, 0.5):
        p, inner = sheared_lattice(24, 2, shift)
        x = p.positions
        miss = laplacian(p, x[:, 1] ** 2, "morris_normalised")[inner].mean() / 2.0
        assert abs(miss - {0.25: 0.99622, 0.5: 0.98957}[shift]) < 1e-4
        for f, lap in quadratics(x, rng):
            for name in TENSOR:
                np.testing.assert_allclose(laplacian(p, f, name)[inner], lap, rtol=0, atol=1e-10 * (1 + abs(lap)))


def test_consistent_normalisation_is_exact_for_quadratics_on_disordered_and_truncated_sets():
    """`morris_consistent`: every quadratic to round-off on a 30 % jittered bounded set, at the truncated faces
    and corners too (where its system is well-posed: here everywhere); `morris_tensor` is not (A_i != A_j and the
    first moment do not vanish there) and says so in its declaration."""
    rng = np.random.default_rng(5)
    p0 = jittered_lattice(20, 2, jitter=0.3, seed=2, periodic=False)
    p = Particles(p0.positions, p0.volumes, p0.h, box=p0.box, periodic=(False, False))
    x = p.positions
    assert laplacian_info("morris_consistent").exact_quadratic and not laplacian_info("morris_tensor").exact_quadratic
    for f, lap in quadratics(x, rng):
        got, fallback = laplacian(p, f, "morris_consistent", return_fallback=True)
        assert not fallback.any()
        np.testing.assert_allclose(got, lap, rtol=0, atol=1e-8 * (1 + abs(lap)))
    inner = np.all((x > 0.3) & (x < 0.7), axis=1)
    assert np.abs(laplacian(p, x[:, 0] ** 2, "morris_tensor")[inner] - 2.0).max() > 0.1


def test_tensor_normalisations_in_1d_3d_and_float32():
    """1-D: one unknown, A_i = 1 / n_i, so `morris_tensor` is `morris_normalised` where n_i = n_j (the pair mean
    of 1/n in place of the inverse of the mean n: they differ at the faces only). 3-D (6 and 9 unknowns): exact for
    a quadratic on a sheared lattice. float32: the same to single precision."""
    p1 = lattice(48, 1, periodic=False)
    x1 = p1.positions[:, 0]
    inner1 = (x1 > 0.2) & (x1 < 0.8)
    f1 = x1**2
    np.testing.assert_allclose(laplacian(p1, f1, "morris_tensor")[inner1],
                               laplacian(p1, f1, "morris_normalised")[inner1], rtol=1e-12)
    p3, inner3 = sheared_lattice(12, 3, 0.5)
    x = p3.positions
    f = x[:, 1] ** 2 + x[:, 0] * x[:, 2] - 0.5 * x[:, 2] ** 2
    for name in TENSOR:
        np.testing.assert_allclose(laplacian(p3, f, name)[inner3], 1.0, rtol=0, atol=1e-10)
    p, inner = sheared_lattice(24, 2, 0.5)
    got = laplacian(p, p.positions[:, 1] ** 2, "morris_tensor", dtype="float32")
    np.testing.assert_allclose(got[inner], 2.0, rtol=0, atol=2e-3)


def test_tensor_normalisation_falls_back_where_the_moments_are_degenerate():
    """Particles on one line of a 2-D set see one direction only: the tensor system is singular, the particles
    fall back to the trace normalisation (marked), and the operator stays symmetric and dissipative."""
    n = 32
    x = np.zeros((n, 2))
    x[:, 0] = (np.arange(n) + 0.5) / n
    p = Particles(x, np.full(n, 1.0 / n**2), np.full(n, 1.3 / n), box=np.array([[0.0, 1.0], [0.0, 1.0]]),
                  periodic=(True, False))
    f = np.sin(2 * np.pi * x[:, 0])
    for name in TENSOR:
        got, fallback = laplacian(p, f, name, return_fallback=True)
        assert fallback.all()
        np.testing.assert_allclose(got, laplacian(p, f, "morris_normalised"), rtol=1e-12, atol=1e-9)
    _, fallback = laplacian(p, f, "morris_normalised", return_fallback=True)
    assert not fallback.any()


def test_vector_fields_are_laplacians_per_component():
    p = jittered_lattice(12, 2, jitter=0.2, seed=1)
    x = p.positions
    u = np.stack([np.sin(2 * np.pi * x[:, 0]), np.cos(2 * np.pi * x[:, 1])], axis=1)
    L = laplacian(p, u, "morris_normalised")
    for a in range(2):
        np.testing.assert_allclose(L[:, a], laplacian(p, u[:, a], "morris_normalised"), rtol=0, atol=1e-12)


def test_the_viscosity_slot_takes_laplacians_only():
    with pytest.raises(InputError, match="'classic' is a gradient plugin, not a laplacian one: the 'viscosity' slot"):
        warp_sph.check_run("poiseuille", operators={"viscosity": "classic"}, dx=0.1)
    with pytest.raises(InputError, match="'morris_consistent' is not symmetric"):
        warp_sph.check_run("poiseuille", operators={"viscosity": "morris_consistent"}, dx=0.1)
    with pytest.raises(InputError, match="'morris' is a laplacian plugin, not a gradient one: the 'pressure_gradient' slot"):
        warp_sph.check_run("poiseuille", operators={"pressure_gradient": "morris"}, dx=0.1)


def test_poiseuille_centreline_without_the_quadrature_bias():
    """Steady Poiseuille flow (t = 1) at a coarse dx = 0.1: with Morris the centreline sits 4.3 % high (the
    bias did not fall with dx: 3.9 % at 0.05, 0.025, 0.0125); the normalised Laplacian is within 1 % (the rest
    falls with dx: docs/validation.md)."""
    out = {}
    for name in ("morris", "morris_normalised", "morris_tensor"):
        r = warp_sph.simulate("poiseuille", operators={"viscosity": name}, dx=0.1, t_end=1.0)
        assert r.status == "ok"
        out[name] = r.measures["centreline_velocity"] / r.measures["centreline_exact"] - 1.0
    assert out["morris"] > 0.03
    assert abs(out["morris_normalised"]) < 0.012
    assert abs(out["morris_tensor"]) < 0.004  # +0.22 % (normalised +0.69 %): the sheared-row part removed
    assert "laplacian moment" in warp_sph.simulate("poiseuille", dx=0.1, t_end=0.01).summary["passes"]
