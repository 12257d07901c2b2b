"""Normalised Morris Laplacian: the Morris pair weight divided by the pair mean of the particle moments
n_i = sum_j w_j lambda_ij r_ij^2 / (2 d) (docs/theory.md §2.8).

On a support with lattice symmetry L(x_a^2) = 2 exactly for every axis, whatever h/dx (Morris: 1.925 at h = 1.3 dx
in 2-D), and L(|x|^2) = 2 d wherever n_i = n_j; the pair mean keeps the weights symmetric, so the operator stays
conservative and negative semi-definite. Not exact for quadratics on disordered sets (no symmetric Laplacian with
a scalar pair weight is, in general); costs one gather pass for n before the Laplacian."""

from warp_sph.plugin import LaplacianSpec
from warp_sph_operators.morris import pair

LAPLACIAN = LaplacianSpec(
    name="morris_normalised",
    pair=pair,
    summary="Morris Laplacian normalised by its second moment (exact for quadratics on lattices, conservative)",
    formula="sum_j w_j 2 lambda^M_ij / (n_i + n_j) (f_j - f_i), n_i = sum_j w_j lambda^M_ij r_ij^2 / (2 d)",
    symmetric=True,
    exact_quadratic_lattice=True,
    normalised=True,
    reference="Morris, Fox & Zhu (1997); second-moment normalisation: this project (docs/theory.md §2.8)",
)
