"""Tensor-normalised Morris Laplacian: the Morris pair weight times the pair mean of e^T A e, with A_i the
per-particle tensor that makes the second-moment quadrature exact for every symmetric Hessian (docs/theory.md §2.8).

    lambda~_ij = lambda^M_ij e_ij^T (A_i + A_j)/2 e_ij,
    A_i from sum_j w_j lambda^M_ij r_ij^2 (e^T A_i e)(e^T H e)/2 = tr H for every symmetric H

(3 unknowns in 2-D, 6 in 3-D; in 1-D A_i = 1/n_i, `morris_normalised` wherever n_i = n_j). Where the trace
normalisation of `morris_normalised` is exact for x_a^2 only on lattice-symmetric supports, this one is exact for
every quadratic wherever neighbouring particles see the same neighbourhood: every lattice, sheared ones included
(rows offset by s, what a shear flow makes of a lattice). The pair mean keeps it symmetric and conservative, and
with A_i positive definite (checked: lambda_min(A_i) n_i >= 0.25, else A_i = I / n_i, the trace normalisation)
dissipative. Not exact on disordered sets or truncated supports (A_i != A_j, and the first moment does not vanish);
`morris_consistent` is, at the price of symmetry."""

from warp_sph.plugin import LaplacianSpec
from warp_sph_operators.morris import pair

LAPLACIAN = LaplacianSpec(
    name="morris_tensor",
    pair=pair,
    summary="Morris Laplacian normalised by its second-moment tensor (exact for quadratics on every lattice, "
            "sheared ones included; conservative)",
    formula="sum_j w_j lambda^M_ij e^T (A_i + A_j)/2 e (f_j - f_i), "
            "sum_j w_j lambda^M_ij r^2 (e^T A_i e)(e^T H e)/2 = tr H",
    symmetric=True,
    exact_quadratic_lattice=True,
    normalised=True,
    normalisation="tensor",
    reference="Morris, Fox & Zhu (1997); tensor normalisation after Fatehi & Manzari (2011): this project "
              "(docs/theory.md §2.8)",
)
