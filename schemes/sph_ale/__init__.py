"""SPH-ALE: Vila's weighted-particle Riemann-solver SPH for weakly-compressible Navier-Stokes flows, as in
SPH-Flow's second family of solvers (Vila 1999; Marongiu et al. 2010; Oger et al. 2016; docs/theory.md §3.5).

    dx_i/dt        = v0_i = u_i (+ du_i, the delta+ shift where the case asks) (transport)
    dw_i/dt        =  w_i sum_j w_j (v0_j - v0_i).A_ij
    d(w rho)_i/dt  = -sum_j 2 w_i w_j [rho (u - v0)]_E . A_ij
    d(w rho u)_i/dt = -sum_j 2 w_i w_j [rho u (x) (u - v0) + p I]_E . A_ij + w_i rho_i (g + <nu lap u>_i)

with A_ij the antisymmetric pair gradient of the `flux` slot's operator (its declared ``flux_pair``, as in the
shallow-water scheme: conservative grad W_ij, renormalised_conservative (B_i + B_j)/2 grad W_ij, lacome
(xi^s_ij - xi^s_ji)/2, lacome_consistent with its row-sum correction) and ()_E the state of the 1-D Riemann
problem along n_ij = (x_j - x_i)/r_ij between the left (i) and right (j) states: the acoustic (linearised) solver
or the exact solver of the Tait EOS (parameter ``riemann``, a compile-time choice). Order 1, or order 2 with MUSCL
reconstruction of (p, u) at the pair midpoint (the `reconstruction` slot's gradient, renormalised by default, and a
limiter). ``dissipation`` sets how much of the solver's pressure dissipation p* - p_bar the momentum flux keeps
(full; limited: Zhang, Hu & Adams 2017, none in expansion; mass: none, so that the Riemann dissipation acts only
through the mass flux on the density and pressure field, like delta-SPH's diffusion).

Why a scheme of its own rather than a ``formulation`` option of wcsph:

* different state: wcsph advances (x, u, rho') with fixed masses; SPH-ALE advances (x, w, w rho, w rho u): the
  volumes evolve with the divergence of the transport field and mass and momentum are per-particle conserved
  quantities exchanged through fluxes (a mass per particle that changes is not wcsph's particle);
* different right-hand side: one Riemann flux per pair replaces the divergence/pressure-gradient pair of
  operators, the artificial viscosity and the density diffusion; wcsph's two slots (divergence, pressure_gradient)
  and its pairing rules (a divergence exact for constants, a conservative gradient) do not apply: SPH-ALE has one
  `flux` slot with the shallow-water scheme's rule (an antisymmetric pair gradient);
* different integrators: the velocity is derived (P/m) after each update, so position Verlet, wcsph's default,
  does not apply.
A ``formulation`` switch would put a branch over all of that into every wcsph pass and its state. What the two
schemes share is reused by import, not copied: the set-up (WCSPHSetup: the wcsph cases run unchanged, their
errors too), the physics struct and Tait EOS, the Adami wall pass, the laminar viscous pair term and the
viscosity slot's Laplacian plugins, the health and diagnostics kernels; and from the core the integrators, the
device clock, the failure record, the cell order, the run loop (checkpoints, outputs).

Walls: Adami dummy particles (the wcsph wall pass: p_w, rho_w extrapolated from the fluid with gravity). In the
Riemann problem of a fluid-wall pair the right state is the mirrored one, u_R = 2 u_w.n - u_L with the wall's
extrapolated pressure: the interface then moves with the wall (u* = u_w.n at equal pressures), the mass flux and the
convective flux through the wall are set to zero (impermeable, exactly), and the wall exerts p*_iw A_iw, where
p* = (p_i + p_w)/2 + Z (u_i - u_w).n grows as the fluid approaches the wall (the acoustic impedance is the
repulsion; at rest it is the wcsph sum form with Adami's p_w, which keeps the hydrostatic balance).

Cases: the scheme runs the wcsph cases (taylor_green, hydrostatic, poiseuille, couette, dam_break): their set-up
returns a WCSPHSetup, which holds everything SPH-ALE needs; their artificial viscosity and density diffusion are
not used (recorded in the run summary under case_terms_not_used); where a case asks for delta+ shifting, the shift
becomes the quasi-Lagrangian transport velocity v0 = u + du (Oger et al. 2016), consistent in ALE since the mass and
volume fluxes carry u - v0. The core's simulate() refuses a
case of another scheme; until it accepts a scheme's declared case schemes, :func:`simulate` and
:func:`build_solver` here run them (same parameter checks, same run loop and files).

Modules: :mod:`.riemann` (the 1-D solvers, numpy edge :func:`~.riemann.star_state`), :mod:`.passes` (the
flux loop), :mod:`.solver` (the run state and right-hand side).
"""

from warp_sph.plugin import (CELL_DIVISIONS, NEIGHBOUR_SEARCH, NEIGHBOUR_SKIN, Param, SchemeSpec,
                             build_solver as _build_solver, simulate as _simulate)

from ..tank.setup import SPH_ALE_BYTES, tank_particles
from .passes import DISSIPATIONS, LIMITERS, WALL_MIRRORS
from .riemann import SOLVERS, star_state
from .solver import SPHALESolver, build, check_operators

#: the schemes whose cases this scheme runs (their set-up objects are WCSPHSetup)
CASE_SCHEMES = ("wcsph",)

SCHEME = SchemeSpec(
    name="sph_ale",
    summary="SPH-ALE: weighted particles with Riemann pair fluxes (acoustic or exact Tait solver, MUSCL), "
            "Adami walls; runs the wcsph cases",
    slots={"flux": ("conservative", "antisymmetric pair gradient A_ij of the Riemann fluxes (its flux_pair)"),
           "reconstruction": ("renormalised", "gradient of (p, u) for the MUSCL reconstruction (order 2)"),
           "viscosity": ("morris_normalised", "Laplacian of the laminar viscous term (a Laplacian plugin)")},
    slot_kinds={"viscosity": "laplacian"},
    case_schemes=CASE_SCHEMES,
    particles=tank_particles,
    bytes_per_particle=SPH_ALE_BYTES,
    check_operators=check_operators,
    build=build,
    params={
        "riemann": Param("acoustic", "1-D Riemann solver of the pair fluxes: acoustic (linearised) or exact (Tait)",
                         str, choices=SOLVERS),
        "order": Param(2, "1 (first order) or 2 (MUSCL reconstruction of p, u)", int, choices=(1, 2)),
        "limiter": Param("minmod", "MUSCL limiter (order 2): minmod, van_leer or none", str, choices=LIMITERS),
        "dissipation": Param("limited", "pressure dissipation p* - p_bar kept in the momentum flux: full, limited "
                                        "(none in expansion, Zhang et al. 2017) or mass (none: mass flux only)",
                             str, choices=DISSIPATIONS),
        "wall_mirror": Param("auto", "the wall pair's mirrored state: pair (the velocity along the pair direction "
                                     "reflected: a Riemann friction of order rho0 c0 |u| along a free-slip wall), "
                                     "normal (reflected across the wall's normal: free-slip walls of a case that "
                                     "gives normals) or auto (normal where it applies, else pair): docs/sph-ale.md",
                             str, choices=("auto",) + tuple(WALL_MIRRORS)),
        "integrator": Param("predictor_corrector", "predictor_corrector (midpoint), rk4, ssp_rk2 or euler", str,
                            choices=SPHALESolver.integrators),
        "cfl": Param(0.25, "dt = cfl * min_i min(h/(c0+|u|), sqrt(h/|a|), 0.5 h^2/nu)", float, gt=0.0),
        "reorder_every": Param(100, "steps between physical sorts of the particle arrays by grid cell (0: never)",
                               int, low=0),
        "neighbour_skin": NEIGHBOUR_SKIN,
        "cell_divisions": CELL_DIVISIONS,
        "neighbour_search": NEIGHBOUR_SEARCH,
        "fail_density_below": Param(0.5, "a fluid density below this fraction of rho0 fails the run", float, gt=0.0,
                                    lt=1.0),
        "fail_density_above": Param(2.0, "a fluid density above this multiple of rho0 fails the run", float,
                                    gt=1.0),
        "surface_lambda": Param(0.6, "correction matrices fall back to the identity where lambda_min(M_i) is below "
                                     "this (a free surface; 0: never)", float, low=0.0, high=1.0),
        "row_sum_iterations": Param(20, "row-sum corrected flux operators: warm-started CG iterations per "
                                        "right-hand side", int, low=1),
        "row_sum_tol": Param(1e-2, "row-sum corrected flux operators: a row residual above this fails the run",
                             float, gt=0.0),
        "row_sum_surface": Param(0.8, "row-sum corrected flux operators: rows whose Shepard sum is below this are "
                                      "left free", float, gt=0.0, lt=1.0),
    },
    fields=("x", "velocity", "density", "pressure", "mass", "volume", "smoothing_length"),
)


def simulate(case: str, operators=None, **params):
    """Run a case (the wcsph cases included) with the sph_ale scheme: ``warp_sph.simulate(case, scheme="sph_ale")``."""
    return _simulate(case, scheme=SCHEME.name, operators=operators, **params)


def build_solver(case: str, operators=None, **params) -> SPHALESolver:
    """The solver of a case with the sph_ale scheme, set up (one right-hand side evaluated), not run:
    ``warp_sph.build_solver(case, scheme="sph_ale")``."""
    return _build_solver(case, scheme=SCHEME.name, operators=operators, **params)


__all__ = ["SCHEME", "SPHALESolver", "build_solver", "simulate", "star_state"]
