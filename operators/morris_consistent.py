"""Consistent Morris Laplacian: the Morris pair weight corrected row by row so that the operator is exact for every
quadratic on any particle set (docs/theory.md §2.8):

    lambda~_ij = lambda^M_ij (e_ij^T A_i e_ij + b_i . e_ji),
    (A_i, b_i) from sum_j w_j lambda~_ij x_ji = 0 and sum_j w_j lambda~_ij x_ji x_ji^T / 2 = I

(5 unknowns in 2-D, 9 in 3-D: the first-moment condition replaces the gradient correction of Fatehi & Manzari
2011 and Schwaiger 2008, so no gradient pass is needed). Exact for quadratics on disordered sets and on truncated
supports (a free surface, a block's faces) wherever the system is well-posed (else the trace normalisation, with
the particle marked). Row-wise: neither symmetric nor conservative, and its weights may be negative (not
dissipative in general); a momentum equation refuses it unless asked (allow_pairing)."""

from warp_sph.plugin import LaplacianSpec
from warp_sph_operators.morris import pair

LAPLACIAN = LaplacianSpec(
    name="morris_consistent",
    pair=pair,
    summary="Morris Laplacian with a row-wise moment correction (exact for quadratics on any set; not "
            "conservative)",
    formula="sum_j w_j lambda^M_ij (e^T A_i e + b_i . e_ji) (f_j - f_i), "
            "sum_j w_j lambda~_ij x_ji = 0, sum_j w_j lambda~_ij x_ji x_ji^T / 2 = I",
    symmetric=False,
    exact_quadratic_lattice=True,
    exact_quadratic=True,
    normalised=True,
    normalisation="consistent",
    reference="Morris, Fox & Zhu (1997); consistent second derivative after Fatehi & Manzari (2011) and "
              "Schwaiger (2008): this project (docs/theory.md §2.8)",
)
