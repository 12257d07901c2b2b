"""Classic (difference) SPH gradient: D(f)_i = sum_j w_j (f_j - f_i) gradW_ij (docs/theory.md §2.2).

Exact for constants by construction on any particle set; exact for linear fields only where the
first moment M1_i = sum_j w_j gradW_ij (x) (x_j - x_i) is the identity, so it underestimates normal
derivatives about twofold at a free surface. Not conservative. Its discrete adjoint under
<f, g>_h = sum_i w_i f_i g_i is `conservative`: <D f, g>_h = -<f, D* g>_h. The pair used by
delta-SPH: difference divergence in continuity, sum pressure gradient in momentum."""

from typing import Any

import warp as wp

from warp_sph.plugin import OperatorSpec


@wp.func
def pair(fi: Any, fj: Any, p: Any):
    return (fj - fi) * p.g_ij


OPERATOR = OperatorSpec(
    name="classic",
    pair=pair,
    summary="difference gradient, exact for constants",
    formula="sum_j w_j (f_j - f_i) gradW_ij",
    exact_constant=True,
    exact_linear=False,
    conservative=False,
    adjoint="conservative",
    reference="Monaghan (1992), ARAA 30:543",
)
