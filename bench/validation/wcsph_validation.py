"""The weakly-compressible validation tables of docs/validation.md: the admissible wcsph pairings on
Taylor-Green, Poiseuille, Couette, the hydrostatic tank and the dam break, each error at three resolutions with
its observed order, the measures, the wall time and the status.

    python bench/validation/wcsph_validation.py                          # all tables, CPU, float64
    python bench/validation/wcsph_validation.py --tables poiseuille --variants default morris
    python bench/validation/wcsph_validation.py --tables taylor_green --set c0=20
    python bench/validation/wcsph_validation.py --tables taylor_green --resolutions 0.04 0.02   # other resolutions

T = t sqrt(2 g / a) for the dam break (a = 1): t_end = 1.806 is T = 8. dam_break_viscous runs with the neighbour
list (skin 0.15: the summation order only), its default end T = 3.06.
"""

import math
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from validation_tables import main  # noqa: E402

VARIANTS = {
    "default": {},
    "morris": {"viscosity": "morris"},  # the default pairing with the unnormalised Laplacian (before issue 11)
    "renormalised": {"divergence": "renormalised", "pressure_gradient": "renormalised_conservative"},
    "lacome": {"divergence": "lacome_strong", "pressure_gradient": "lacome"},
    "classic": {"divergence": "classic", "pressure_gradient": "conservative"},
}
#: table -> (case, parameters, resolutions, errors shown, measures shown)
TABLES = {
    "taylor_green": ("taylor_green", dict(t_end=1.0), (0.04, 0.02, 0.01),
                     ("velocity_l1_vector", "velocity_l1", "velocity_linf", "kinetic_energy_error",
                      "ke_decay_rate_error"), ()),
    "poiseuille": ("poiseuille", dict(t_end=1.0), (0.1, 0.05, 0.025), ("velocity_l2",),
                   ("centreline_velocity", "centreline_exact")),
    "couette": ("couette", dict(t_end=1.0), (0.1, 0.05, 0.025), ("velocity_l2",), ()),
    "hydrostatic": ("hydrostatic", dict(t_end=3.0), (0.1, 0.05, 0.025),
                    ("pressure_l2", "pressure_l2_nominal", "max_velocity"), ("column_height_exact",)),
    "dam_break": ("dam_break", dict(t_end=8 / math.sqrt(2 * 9.81)), (0.1, 0.05, 0.03),
                  ("front_edge_error", "front_error", "front_edge_error_ko"),
                  ("T_end", "penetrated", "front_T1", "front_T2", "front_T3", "height_T1", "height_T2",
                   "height_T3", "column_T1", "column_T2", "column_T3", "depth_T1", "depth_T2", "depth_T3")),
    # the converged reference of issue 11 (docs/validation.md §2.3): Re = 313, alpha = 0, to T = 3.06
    "dam_break_viscous": ("dam_break_viscous", dict(neighbour_skin=0.15), (0.04, 0.02, 0.01),
                          ("front_ref_error", "depth_ref_error"),
                          ("penetrated", "front_T1", "front_T2", "front_T3", "depth_T1", "depth_T2", "depth_T3")),
}

if __name__ == "__main__":
    main(__doc__, TABLES, VARIANTS)
