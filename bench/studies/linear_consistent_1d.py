"""A host prototype (numpy / scipy, 1-D, periodic) of the next operator issue 20 points to: an antisymmetric pair
gradient whose rows sum to zero *and* whose first moments are exact, on any particles and smoothing lengths.

`lacome_consistent` (docs/theory.md §2.7) corrects an antisymmetric pair gradient A0 by (q_i - q_j) psi_ij so that
sum_j w_j A_ij = 0: conservative and exact for constants, not for linear fields; on the shallow-water sets whose h
is drawn independently per particle (particle_line's h_variation) its error stalls (docs/validation.md §1.2-1.3).
Here the correction is the smallest one, in the psi-weighted norm over the pairs, that meets both constraint sets:

    minimise sum_pairs (A_ij - A0_ij)^2 / psi_ij   subject to   sum_j w_j A_ij = 0,  sum_j w_j A_ij x_ji = 1,

with A_ji = -A_ij. Its Lagrange multipliers give A_ij = A0_ij + psi_ij [w_j lam_i - w_i lam_j + (w_j L_i + w_i L_j)
x_ji] (antisymmetric for any lam, L: d + d^2 unknowns per particle in d dimensions) and the symmetric
positive-semi-definite system K y = c - G A0, K = G Psi G^T (here solved directly; on the device it would be a CG
like warp_sph.rowsum's). order 0 keeps only the row sums: the row-sum correction of §2.7 on the mean-h renormalised
pair 1/2 (B_i + B_j) W'(r, (h_i + h_j) / 2), which the Warp operators reproduce to the digits printed.

Printed per set (jittered positions, h = 1.3 dx (1 + hv U(-1, 1)) drawn per particle, Wendland C2, equal volumes):
the pointwise RMS error of the gradient of sin(2 pi x) over 2 pi, the weak error of one bump (docs/theory.md §2.7),
and the largest constraint residual of the solve (relative). On the jittered variable-h set it reaches 1e-3 to
1e-2 past n = 160: there K has several null vectors (G is rank-deficient: 2n constraints on ~2.35n pairs at
h = 1.3 dx, and particles with a single neighbour on one side make constraint sets locally dependent) and the
right-hand side is not orthogonal to all of them, so the constraints cannot all hold on that stencil; the solve
returns the least-squares compromise (measured by an SVD of G Psi^1/2: 2 / 10 null vectors at n = 160 / 320, the
right-hand side 3e-5 / 7e-5 out of the range). With --h-factor 1.6 the constraints are feasible (the constants' null
vector only, the right-hand side in the range to 2e-16) and the residual printed (up to 2e-4 at n = 640) is the
conditioning of the regularised direct solve (cond(G Psi^1/2) 3.7e5 / 3.0e6 at n = 160 / 320).

    python bench/studies/linear_consistent_1d.py [--n 40 80 160 320 640] [--seed 0] [--h-factor 1.3]
"""

import argparse

import numpy as np


def dwdr(r, h):
    # the 1-D Wendland C2 kernel W = 5 / (8 h) (1 - q / 2)^3 (1.5 q + 1), q = r / h < 2: its dW/dr
    q = r / h
    s = 1 - q / 2
    return np.where(q < 2.0, 5.0 / (8.0 * h * h) * (-1.5 * s * s * (1.5 * q + 1) + 1.5 * s ** 3), 0.0)


def particle_set(n, jitter, hv, seed, h_factor=1.3):
    rng = np.random.default_rng(seed)
    dx = 1.0 / n
    x = (np.arange(n) + 0.5) * dx + jitter * dx * rng.uniform(-1, 1, n)
    return x, np.full(n, dx), h_factor * dx * (1 + hv * rng.uniform(-1, 1, n))


def pairs(x, h, period=1.0):
    """i < j within 2 max(h_i, h_j) (minimum image on the period): I, J, x_j - x_i."""
    I, J, X = [], [], []
    for i in range(len(x)):
        d = x - x[i]
        d -= period * np.round(d / period)
        js = np.nonzero((np.abs(d) < 2.0 * np.maximum(h[i], h)) & (np.arange(len(x)) > i))[0]
        I += [i] * len(js)
        J += list(js)
        X += list(d[js])
    return np.array(I), np.array(J), np.array(X)


def corrected(x, w, h, order, period=1.0, weighted=True, mu=0.0):
    """The corrected pair gradient over the pairs i < j: (I, J, x_j - x_i, A_ij, the mean-h kernel gradient g_ij,
    the renormalisation B, the largest row and first-moment residuals). order 0: rows only; 1: rows and first
    moments. weighted=False: the minimal correction in the w_i w_j-weighted norm, delta A_ij = psi_ij [q_i - q_j +
    (Q_i + Q_j) x_ji] (plain unknowns, a symmetric system W R(delta A)), instead of psi_ij [w_j q_i - w_i q_j + ...].
    mu > 0 (order 1): rows and moments in regularised least squares, (K + mu diag K) y = c - G A0, then the rows
    exactly on top (a rows-only correction of that A)."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as sla

    n = len(x)
    I, J, X = pairs(x, h, period)
    r = np.abs(X)
    g = dwdr(r, 0.5 * (h[I] + h[J])) * np.sign(-X)  # d/dx_i W(|x_i - x_j|, mean h)
    m = np.zeros(n)
    np.add.at(m, I, w[J] * g * X)
    np.add.at(m, J, w[I] * g * X)
    B = 1.0 / m  # 1-D renormalisation
    A0 = 0.5 * (B[I] + B[J]) * g
    psi = np.abs(dwdr(r, np.maximum(h[I], h[J])))
    if not weighted:  # the norm sum_pairs w_i w_j |dA|^2 / psi: dA = psi / (w_i w_j) G^T y
        psi = psi / (w[I] * w[J])
    k = np.arange(len(I))
    rows = [I, J]
    vals = [w[J], -w[I]]
    c = np.zeros(2 * n if order == 1 else n)
    if order == 1:  # first moments: pair (i, j) enters row i as w_j A x_ji and row j as w_i (-A)(x_ij) = w_i A x_ji
        rows += [n + I, n + J]
        vals += [w[J] * X, w[I] * X]
        c[n:] = 1.0
    G = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.tile(k, len(rows)))), shape=(len(c), len(I)))

    def solve(G, c, A0, mu):
        K = (G @ sp.diags(psi) @ G.T).tocsc()
        if mu > 0:
            K = K + mu * sp.diags(K.diagonal(), format="csc")
        reg = K + 1e-13 * abs(K.diagonal()).max() * sp.identity(K.shape[0], format="csc")  # the constants' null space
        rhs = c - G @ A0
        y = sla.spsolve(reg, rhs)
        for _ in range(3):
            y += sla.spsolve(reg, rhs - K @ y)
        return A0 + psi * (G.T @ y)

    A = solve(G, c, A0, mu if order == 1 else 0.0)
    if order == 1 and mu > 0:
        A = solve(G[:n], c[:n], A, 0.0)
    res = G @ A - c
    return I, J, X, A, g, B, float(np.abs(res[:n]).max()), float(np.abs(res[n:]).max()) if order == 1 else 0.0


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, nargs="+", default=[40, 80, 160, 320, 640])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--h-factor", type=float, default=1.3, help="h / dx before the variation")
    a = ap.parse_args()
    xq, wq = np.polynomial.legendre.leggauss(4000)
    xq, wq = 0.5 * (xq + 1), 0.5 * wq
    phi = lambda s: np.clip(1 - ((s - 0.5) / 0.3) ** 2, 0, None) ** 4  # noqa: E731
    f = lambda s: np.sin(2 * np.pi * s)  # noqa: E731
    df = lambda s: 2 * np.pi * np.cos(2 * np.pi * s)  # noqa: E731
    exact = np.sum(wq * phi(xq) * df(xq))
    print("set, constraints: pointwise RMS / weak error [solve residual] at n = " + " ".join(map(str, a.n)))
    for jitter, hv in ((0.3, 0.0), (0.0, 0.3), (0.3, 0.3)):
        for order in (0, 1):
            cells, pts = [], []
            for n in a.n:
                x, w, h = particle_set(n, jitter, hv, a.seed, a.h_factor)
                I, J, _, A, _, _, res_rows, res_moments = corrected(x, w, h, order)
                res = max(res_rows, res_moments)
                fx = f(x)
                g = np.zeros(n)  # sum_j w_j (f_j - f_i) A_ij (= the conservative sum form once the rows vanish)
                np.add.at(g, I, w[J] * (fx[J] - fx[I]) * A)
                np.add.at(g, J, w[I] * (fx[I] - fx[J]) * (-A))
                pt = float(np.sqrt(np.mean((g - df(x)) ** 2)) / (2 * np.pi))
                weak = abs(np.sum(w * phi(x) * g) - exact) / abs(exact)
                pts.append(pt)
                cells.append(f"{pt:.2e} / {weak:.1e} [{res:.0e}]")
            order_pt = np.log(pts[0] / pts[-1]) / np.log(a.n[-1] / a.n[0])
            name = "rows + first moments" if order else "rows only (the §2.7 correction, mean-h pair)"
            print(f"jitter {jitter}, h_variation {hv}, {name}: " + "; ".join(cells) + f"  (pointwise order "
                  f"{order_pt:.2f})", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
