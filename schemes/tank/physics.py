# NOTE: no `from __future__ import annotations` here: Warp must evaluate kernel annotations.
"""The physics of the weakly-compressible scheme: constants, the equation of state and the pair terms.

    p = B ((rho / rho0)^gamma - 1) + p_bg,   B = rho0 c0^2 / gamma          (Tait, docs/theory.md §3.1)

Density is stored as its deviation rho' = rho - rho0 (in float32 the continuity increments dt drho/dt of a stiff
case fall below the resolution of rho itself, ~6e-5 at rho0 = 1000; rho' keeps them), and the EOS is evaluated
from rho' so that small pressures keep their digits too: for an integer gamma as the binomial polynomial
B x sum_k C(gamma, k) x^(k-1), x = rho'/rho0, otherwise as B expm1(gamma log1p(x)) (tait_func).

Each optional term is a :class:`Term`: its name (the key the kernels are specialised on), what it computes, its
reference, and the passes it needs before the interaction loop.
"""

import functools
import math
from dataclasses import dataclass

import warp as wp

from warp_sph.plugin import warp_types


@dataclass(frozen=True)
class Term:
    """An optional physics term of the scheme."""

    name: str
    summary: str
    reference: str = ""
    pre_passes: tuple = ()  # passes launched before the interaction loop because of this term
    post_passes: tuple = ()  # passes launched after the integrator's step


TERMS = {t.name: t for t in (
    Term("gravity", "body force g, optionally ramped in over t_damp", "Adami, Hu & Adams (2012) eq. 13"),
    Term("laminar_viscosity", "m_j (mu_i + mu_j)/(2 rho_i rho_j) lambda_ij (u_j - u_i), lambda_ij the pair weight of "
         "the viscosity slot's Laplacian", "Morris, Fox & Zhu (1997), JCP 136:214; docs/theory.md §2.8"),
    Term("artificial_viscosity", "-m_j Pi_ij gradW_ij for approaching pairs", "Monaghan (1992), ARAA 30:543"),
    Term("wall_pairs_inviscid", "the artificial viscosity left out of the fluid-wall pairs (a friction of order "
         "alpha c0 h at a free-slip wall otherwise)", "docs/validation.md §2.3"),
    Term("wall_pairs_av_normal", "the artificial viscosity of the fluid-wall pairs with the wall's ghost velocity "
         "mirrored across its normal (the approach resisted, no friction along the wall)", "docs/validation.md §2.3"),
    Term("wall_divergence_mirrored", "the continuity sum's wall pairs read the wall's ghost velocity with the fluid's "
         "normal component mirrored (u_w - beta ((u~ - u_w).n_w) n_w, u~ the fluid's Shepard average, beta the wall "
         "pass's extrapolation ratio): a particle approaching a wall is compressed by the velocity jump a "
         "no-penetration wall imposes, not by its own speed alone", "docs/validation.md §2.3"),
    Term("diffusion_molteni", "delta h c0 sum_j V_j 2 (rho_j - rho_i) (x_j - x_i).gradW_ij / r^2",
         "Molteni & Colagrossi (2009), CPC 180:861"),
    Term("diffusion_antuono", "the Molteni term minus the renormalised density gradient's linear part "
         "(keeps the hydrostatic state)", "Antuono et al. (2010), CPC 181:532",
         pre_passes=("correction matrix", "density gradient")),
    Term("walls", "dummy wall particles with pressure, density and velocity extrapolated from the fluid",
         "Adami, Hu & Adams (2012), JCP 231:7057", pre_passes=("walls",)),
    Term("no_slip", "wall velocity 2 u_wall - u~ in the viscous term", "Adami, Hu & Adams (2012)"),
    Term("wall_divergence_uncorrected", "the continuity sum's wall pairs without the divergence's correction "
         "matrices (B_i = B_j = I for wall neighbours)", "docs/validation.md §2.3"),
    Term("wall_gradient_uncorrected", "the pressure-gradient sum's wall pairs without the operator's correction "
         "matrices (B_i = B_j = I for wall neighbours)", "docs/validation.md §2.3"),
    Term("summation_density", "rho_i = sum_j m_j W_ij instead of the continuity equation",
         pre_passes=("summation density",)),
    Term("shifting", "delta+ particle shifting", "Sun et al. (2017), CMAME 315:25", post_passes=("shifting",)),
    Term("shifting_free_surface", "delta+ particle shifting, normal part removed at a free surface",
         "Sun et al. (2017)", post_passes=("shifting",)),
    Term("variable_h", "h_i = h_factor (m_i / rho_i)^(1/d) from the particle volume", pre_passes=("h from volume",)),
)}


@functools.cache
def physics_struct(dtype: str):
    """The constants every WCSPH kernel reads (one struct argument)."""
    T, vec, _ = warp_types(dtype)

    @wp.struct
    class Physics:
        g: vec
        nu: T
        alpha: T
        delta: T
        c0: T
        rho0: T
        tait_B: T  # B = rho0 c0^2 / gamma
        gamma: T
        p_bg: T
        wall_clamp: int

    return Physics


@functools.cache
def log1p_func(dtype: str):
    """log(1 + x) accurate for small x (Goldberg's form; Warp has no builtin)."""
    T = warp_types(dtype)[0]

    @wp.func
    def log1p(x: T):
        u = T(1.0) + x
        if u == T(1.0):
            return x
        return wp.log(u) * x / (u - T(1.0))

    return log1p


@functools.cache
def expm1_func(dtype: str):
    """exp(y) - 1 accurate for small y (Kahan's form; Warp has no builtin)."""
    T = warp_types(dtype)[0]

    @wp.func
    def expm1(y: T):
        u = wp.exp(y)
        if u == T(1.0):
            return y
        um = u - T(1.0)
        if um == T(-1.0):
            return T(-1.0)
        return um * y / wp.log(u)

    return expm1


#: Tait exponents up to this, when integers, get the law as the polynomial it is (tait_func)
MAX_POLYNOMIAL_GAMMA = 12


@functools.cache
def tait_func(dtype: str, gamma: float):
    """wp.func tait(phys, rho') = (rho / rho0)^gamma - 1 from the density deviation rho' = rho - rho0; the EOS is
    p = B tait + p_bg. For an integer gamma <= MAX_POLYNOMIAL_GAMMA (the usual 7) the polynomial it is,
    (1 + x)^gamma - 1 = x sum_k C(gamma, k) x^(k-1), x = rho'/rho0 (Horner, the binomial coefficients compiled
    in): no cancellation at small x, so as accurate as expm1(gamma log1p(x)) (tests: within 4e-16 of numpy's in
    float64) and ~5x cheaper (that form takes two logarithms, an exponential and three divisions: 50 us of a
    1.2 ms dam-break step at dx 0.03 on the CPU, the polynomial 12 us). Any other gamma: expm1(phys.gamma
    log1p(x)). Differentiable either way (the forward EOS of the differentiable runs is this one too)."""
    g = int(round(gamma))
    if not (g == gamma and 1 <= g <= MAX_POLYNOMIAL_GAMMA):
        return _tait_general(dtype)
    T = warp_types(dtype)[0]
    P = physics_struct(dtype)
    coef = wp.constant(wp.types.vector(length=g, dtype=T)(*[T(math.comb(g, k)) for k in range(g, 0, -1)]))

    @wp.func
    def tait_polynomial(phys: P, rho_dev: T):
        x = rho_dev / phys.rho0
        s = T(0.0)
        for k in range(wp.static(g)):
            s = s * x + coef[k]
        return s * x

    return tait_polynomial


@functools.cache
def _tait_general(dtype: str):
    """wp.func (rho / rho0)^gamma - 1 = expm1(phys.gamma log1p(rho'/rho0)), for any gamma."""
    T = warp_types(dtype)[0]
    P = physics_struct(dtype)
    log1p, expm1 = log1p_func(dtype), expm1_func(dtype)

    @wp.func
    def tait_general(phys: P, rho_dev: T):
        return expm1(phys.gamma * log1p(rho_dev / phys.rho0))

    return tait_general


@functools.cache
def density_funcs(dtype: str):
    """(pressure, density_deviation): p(rho') = B expm1(gamma log1p(rho'/rho0)) + p_bg and its inverse, with
    log1p / expm1 accurate for small arguments (Goldberg's and Kahan's forms; Warp has neither builtin)."""
    T = warp_types(dtype)[0]
    P = physics_struct(dtype)
    log1p = log1p_func(dtype)
    expm1 = expm1_func(dtype)
    tait = _tait_general(dtype)

    @wp.func
    def pressure(phys: P, rho_dev: T):
        return phys.tait_B * tait(phys, rho_dev) + phys.p_bg

    @wp.func
    def density_deviation(phys: P, p: T):
        x = wp.max((p - phys.p_bg) / phys.tait_B, T(-1.0 + 1.0e-6))
        return phys.rho0 * expm1(log1p(x) / phys.gamma)

    return pressure, density_deviation


@functools.cache
def pair_terms(dtype: str, antuono: bool):
    """(laminar_viscosity, artificial_viscosity, density_diffusion) pair funcs. The last two take
    fac = (1/r) dW/dr(r, h_ij), so that gradW_ij = fac x_ij and x_ij.gradW_ij / r^2 = fac; the viscous one takes the
    pair weight lambda_ij of the viscosity slot's Laplacian (warp_sph.laplacian)."""
    T, vec, _ = warp_types(dtype)

    @wp.func
    def laminar_viscosity(mj: T, rhoi: T, rhoj: T, nu: T, lam: T, vij: vec):
        # mu = rho nu, Morris et al. (1997)'s density weighting: m_j (mu_i + mu_j)/(2 rho_i rho_j) lambda_ij (u_j - u_i)
        return (-mj * nu * (rhoi + rhoj) * lam / (T(2.0) * rhoi * rhoj)) * vij

    @wp.func
    def artificial_viscosity(mj: T, rhoi: T, rhoj: T, alpha: T, c0: T, xij: vec, r2: T, hij: T, fac: T, vij: vec):
        # Monaghan (1992): -m_j Pi_ij gradW_ij, Pi_ij = -alpha c0 mu_ij / rho_ij for approaching pairs,
        # mu_ij = h u_ij.x_ij / (r^2 + 0.01 h^2), rho_ij = (rho_i + rho_j)/2
        vx = wp.dot(vij, xij)
        out = vec()
        if vx < T(0.0):
            out = (T(2.0) * mj * alpha * c0 * hij * vx * fac / ((r2 + T(0.01) * hij * hij) * (rhoi + rhoj))) * xij
        return out

    @wp.func
    def density_diffusion(dji: T, gri: vec, grj: vec, xij: vec, fac: T):
        # psi_ij . gradW_ij with psi = [2 (rho_j - rho_i) - (grad rho_i + grad rho_j).(x_j - x_i)] (x_j - x_i)/r^2;
        # dji = rho'_j - rho'_i, exact in the deviations
        s = T(2.0) * dji
        if wp.static(antuono):
            s = s + wp.dot(gri + grj, xij)
        return -s * fac

    return laminar_viscosity, artificial_viscosity, density_diffusion


#: the gradient that supplies grad rho (Antuono diffusion) and grad h (operators on variable h)
AUX_GRADIENT = "renormalised"


#: extensive quantities: a 2-D run is per unit depth (one length less than in 3-D)
_EXTENSIVE = {2: {"mass": "M L-1", "volume": "L2", "kinetic_energy": "M L T-2", "energy": "M L T-2",
                  "momentum": "M T-1", "momentum_*": "M T-1"},
              3: {"mass": "M", "volume": "L3", "kinetic_energy": "M L2 T-2", "energy": "M L2 T-2",
                  "momentum": "M L T-1", "momentum_*": "M L T-1"}}


def tank_dimensions(dim: int) -> dict:
    """Dimensions of the tank schemes' fields and diagnostics (warp_sph/io/units.py)."""
    return {"x": "L", "velocity": "L T-1", "density": "M L-3", "pressure": "M L-1 T-2", "smoothing_length": "L",
            "t": "T", "dt": "T", "step": "1", "max_velocity": "L T-1", "density_min": "M L-3", "density_max": "M L-3",
            "front_x": "L", "front_floor_x": "L", "column_y": "L", "column_connected_y": "L", "wall_depth": "L",
            "pressure_*": "M L-1 T-2", "row_sum_residual": "1", "mach": "1", "density_variation": "1",
            "through_walls": "1", "through_walls_slot": "1", **_EXTENSIVE[dim]}
