"""Well-balanced SPH-finite-volume scheme for the 1-D shallow-water equations (docs/theory.md §4.2-4.3).

    dt h + dx(hu) = 0,        dt(hu) + dx(hu^2 + g h^2/2) = -g h dx Z

Weighted particles (Vila): d(w_i U_i)/dt = -w_i sum_j w_j 2 G_ij dW_ij + w_i S_i, with dW_ij the
antisymmetric pair gradient of the `flux` operator (its declared ``flux_pair``) and a numerical flux
G_ij between the pair:

* form "wb_x" (H = h + Z, X = h/H): mass diffusion on H, momentum flux hu^2 + g/2 X_ij H_ij^2 with the
  pressure written pairwise, g/2 X_ij (H_ij^2 - H_i^2), so that it cancels the source g/2 H_i^2 sum 2 X_ij
  dW_ij term by term: the lake at rest is exact for any positions, weights and smoothing lengths, and
  mass is conserved exactly (antisymmetric pairs). Rusanov flux.
* form "hydrostatic": the pairwise hydrostatic reconstruction (Audusse et al. 2004 adapted to pairs):
  Z* = max(Z_i, Z_j), h*_i = max(0, H_i - Z*), momentum in difference form. Exact at rest including
  emerged bumps, positive depths under dt sum_j 2 w_j |dW_ij| lambda_ij <= 1 (forward Euler). Rusanov or HLL.

First order, or second order with MUSCL reconstruction of (H, q) (wb_x) or (H, u) (hydrostatic) at the pair
midpoint (parameter `limiter`: by default superbee where the initial state has dry particles, MC elsewhere in the
hydrostatic form, minmod in wb_x, on the `reconstruction` operator's gradient) and SSP-RK2.
Particles fixed (Eulerian) or moving with the flow (Lagrangian, v0 = u, weights dw_i/dt = w_i sum_j w_j (u_j -
u_i) dW_ij). Boundaries by mirror ghost particles: walls (q -> -q), inflow discharge, outflow depth,
transmissive; or periodic. dt adapts to the pair spectral radius, reduced on the device (no atomics, no host
synchronisation inside a chunk).

Modules: :mod:`.fluxes` (numerical fluxes and forms), :mod:`.passes` (the kernels), :mod:`.setup` (what a case
hands the scheme), :mod:`.solver` (the run state and right-hand side), :mod:`.cases` (the verification cases).
"""

from warp_sph.plugin import NEIGHBOUR_SEARCH, Param, SchemeSpec, operator_names, scaled_count

from .fluxes import FLUX_FUNCTIONS, FORMS, LIMITERS, RECONSTRUCTED
from .rules import check_operators
from .setup import ShallowWaterSetup, as_bathymetry, particle_line
from .solver import ShallowWaterSolver, build

SCHEME = SchemeSpec(
    name="shallow_water",
    summary="well-balanced SPH-FV scheme for the 1-D shallow-water equations (H/X form, hydrostatic reconstruction)",
    # default flux: the renormalised pair with its rows and first moments corrected (consistent_linear): on a
    # lattice it is renormalised_conservative (first moment exact; conservative's is 1.010 at h = 1.3 dx with
    # Wendland C2: waves 1 % fast, an error that stalls under refinement), on disordered particles with any h it
    # converges where renormalised_conservative diverges (docs/validation.md §1.3, issue 38); sphinx solves the
    # moments exactly at ten times the set-up cost (docs/sphinx.md)
    slots={"flux": ("consistent_linear", "antisymmetric pair gradient A_ij of the pair fluxes (its flux_pair)"),
           "reconstruction": ("renormalised", "gradient of (H, q) for the MUSCL reconstruction (order 2)")},
    particles=lambda case, p: scaled_count(case, p, lambda s: (len(s.x), 1)),
    bytes_per_particle={1: 600},  # measured 247 B (stoker), with a margin for ghosts and the row-sum solve
    check_operators=check_operators,
    build=build,
    params={
        "form": Param("auto", "wb_x (H/X form, exact lake at rest), hydrostatic (wet/dry, emerged bumps) or auto "
                              "(hydrostatic where the initial state has dry particles or the flux is HLL)", str,
                      choices=("auto",) + tuple(FORMS)),
        "flux_function": Param("rusanov", "rusanov or hll (hll with form=hydrostatic)", str,
                               choices=tuple(FLUX_FUNCTIONS)),
        "order": Param(2, "2 (MUSCL, SSP-RK2; the default: first order leaves the Ritter front ~20 % behind at "
                          "dx 0.05-0.025) or 1 (first order, forward Euler)", int, choices=(1, 2)),
        "limiter": Param("auto", "MUSCL limiter of order 2 (pair form, fluxes.LIMITERS): " + ", ".join(LIMITERS) +
                         ", or auto: superbee where the initial state has dry particles (a wet/dry front: its thin "
                         "tip lags behind with the smoother limiters, docs/validation.md §1.3), mc elsewhere in the "
                         "hydrostatic form, minmod "
                         "with wb_x (mc leaves bump_transcritical unsteady and the jittered Stoker's order below 0.5; "
                         "docs/validation.md §1)", str, choices=("auto",) + tuple(LIMITERS)),
        "reconstruct": Param("auto", "what MUSCL reconstructs beside the surface H (order 2): discharge (H, q), "
                                     "velocity (H, u), or auto (velocity with the hydrostatic form, where a thin "
                                     "film's u = q / h from separately limited h and q would run ahead of a wet/dry "
                                     "front; discharge with wb_x)", str, choices=("auto",) + tuple(RECONSTRUCTED)),
        "lagrangian": Param(False, "particles move with the flow (weights evolve)", bool),
        "h_variation": Param(0.0, "relative amplitude of the per-particle variation of h", float, low=0.0, lt=0.9),
        "cfl": Param(0.0, "dt = cfl / max_i sum_j 2 w_j |dW_ij| lambda_ij (0: 0.9 at order 1, 0.45 at order 2)",
                     float, low=0.0),
        "dt_min": Param(1e-10, "a smaller time step before t_end is a failure", float, gt=0.0),
        "h_dry": Param(1e-6, "dry threshold: u = 0 where h <= h_dry", float, low=0.0),
        "g": Param(9.81, "gravity", float, gt=0.0),
        "neighbour_search": NEIGHBOUR_SEARCH,
        "grad_h_operator": Param("renormalised", "operator giving grad h where the flux operator needs it", str,
                                 choices=operator_names),
        "fail_depth_below": Param(0.0, "a depth below this fails the run (0: a negative depth)", float),
        "row_sum_tol": Param(0.0, "row-sum corrected flux operators (lacome_consistent): the solve's tolerance on "
                                  "max_i |sum_j w_j A_ij| h_i on fixed particles (0: 1e-12 in float64, 1e-5 in "
                                  "float32); on moving ones the residual above which the run fails (0: 1e-4)", float,
                             low=0.0),
        "row_sum_iterations": Param(0, "row-sum corrected flux operators on moving particles: warm-started CG "
                                       "iterations per right-hand side (0: 20 for the rows alone, 80 with the first "
                                       "moments, whose stage moves q every step)", int, low=0),
        "moment_mu": Param(1e-2, "first-moment corrected flux operators (consistent_linear): the regularisation of "
                                 "the moment solve (smaller: moments closer to exact, more iterations)", float,
                           gt=0.0),
        "row_sum_surface": Param(0.8, "row-sum corrected flux operators: rows whose Shepard sum is below this (a dry "
                                      "edge) are left free", float, gt=0.0, lt=1.0),
    },
    fields=("x", "depth", "discharge", "velocity", "surface", "bed", "weight", "smoothing_length"),
)

__all__ = ["SCHEME", "ShallowWaterSetup", "ShallowWaterSolver", "as_bathymetry", "particle_line"]
