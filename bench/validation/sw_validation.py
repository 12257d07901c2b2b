"""The shallow-water validation tables of docs/validation.md, regenerated: every admissible flux operator on the
dam breaks (Stoker, Ritter; lattice and 30 % jittered variable-h particles, order 2) and the Goutal bump cases,
each error at three resolutions with its observed order, and the wall time of the run.

    python bench/validation/sw_validation.py                 # all tables, CPU, float64 (about an hour on 2 cores)
    python bench/validation/sw_validation.py --tables stoker_lattice ritter_jittered --json out.json

The lake at rest (long runs) is bench/validation/lake_at_rest.py.
"""

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from validation_tables import main  # noqa: E402

FLUXES = {n: n for n in ("conservative", "renormalised_conservative", "lacome", "lacome_consistent",
                        "consistent_linear")}
JIT = dict(jitter=0.3, h_variation=0.3, order=2)
DAM = (0.05, 0.025, 0.0125)
BUMP = (0.1, 0.05, 0.025)
#: table -> (case, parameters, resolutions, errors shown, measures shown)
TABLES = {
    "stoker_lattice": ("stoker", dict(order=2), DAM, ("h_l1", "h_l1_disturbed", "middle_depth_error",
                                                      "middle_velocity_error"), ()),
    "stoker_jittered": ("stoker", JIT, DAM, ("h_l1", "h_l1_disturbed", "middle_depth_error",
                                             "middle_velocity_error"), ()),
    "ritter_lattice": ("ritter", dict(order=2), DAM, ("h_l1", "u_l1_wet", "front_error"), ("front_position",)),
    "ritter_jittered": ("ritter", JIT, DAM, ("h_l1", "u_l1_wet", "front_error"), ("front_position",)),
    "bump_shock": ("bump_shock", dict(order=2), BUMP, ("shock_error", "discharge_l1_smooth"),
                   ("shock_position", "mass_rate")),
    "bump_subcritical": ("bump_subcritical", dict(order=2), BUMP, ("h_l1", "discharge_l1"), ("mass_rate",)),
    "bump_transcritical": ("bump_transcritical", dict(order=2), BUMP, ("h_l1", "discharge_l1"), ("mass_rate",)),
}

if __name__ == "__main__":
    main(__doc__, TABLES, FLUXES)
