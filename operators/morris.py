"""Morris Laplacian: L(f)_i = sum_j w_j 2 (x_ij . gradW_ij) / (r_ij^2 + 0.01 h_ij^2) (f_i - f_j) (docs/theory.md §2.8).

The viscous term of Morris, Fox & Zhu (1997): symmetric and conservative, negative semi-definite, first order in
the gradient of the field only (no second derivatives of the kernel). Its quadrature misses the second moment at a
fixed h/dx: L(x^2) = 1.925 instead of 2 on the 2-D lattice at h = 1.3 dx with Wendland C2 (1.5 % of it from the
0.01 h^2 regularisation), which puts a steady Poiseuille centreline 3.9 % high at every resolution; use
`morris_normalised` to remove it."""

from typing import Any

import warp as wp

from warp_sph.plugin import LaplacianSpec


@wp.func
def pair(q: Any):
    # lambda_ij = -2 (x_ij . gradW_ij) / (r^2 + eta^2) = -2 dWdr_r r^2 / (r^2 + 0.01 h^2) >= 0
    return type(q.r)(-2.0) * q.dWdr_r * q.r2 / (q.r2 + type(q.r)(0.01) * q.h_ij * q.h_ij)


LAPLACIAN = LaplacianSpec(
    name="morris",
    pair=pair,
    summary="Morris et al. (1997) viscous Laplacian (symmetric, conservative)",
    formula="sum_j w_j 2 x_ij.gradW_ij / (r^2 + 0.01 h^2) (f_i - f_j)",
    symmetric=True,
    exact_quadratic_lattice=False,
    reference="Morris, Fox & Zhu (1997), J. Comput. Phys. 136:214",
)
