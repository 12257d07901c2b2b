"""Issue 20's floor, tried on a host prototype (numpy / scipy, 1-D): the Ritter dry-bed dam break by an SPH-FV
scheme whose antisymmetric pair gradient A_ij either has zero rows only (a row-sum correction as in
`lacome_consistent`, on the mean-h renormalised pair; its exact form (q_i - q_j) psi_ij with --unweighted) or zero
rows *and* exact first moments (the minimal correction of bench/studies/linear_consistent_1d.py), on the issue's set
(30 % jitter, h drawn per particle +-30 %); --stoker runs the wet-bed dam break instead.

Not the library's solver: fixed particles on a periodic line of length 40 (water on [-20, 0), dry on [0, 20): the
mirrored dam at the seam stays outside [-6, 10], where the errors are taken, until t = 1), dU_i/dt = -sum_j w_j
2 G_ij A_ij with Rusanov's G_ij between MUSCL states (h, u) at the pair midpoint (renormalised slopes, Roe's
superbee on the pair, the interface depth kept in [0, 2 h], first order at a pair with a dry side), SSP-RK2 at
dt = 0.45 / max_i sum_j 2 w_j |A_ij| lambda_ij, h_dry = 1e-6. Both variants share everything but A. Printed: h_l1
(weighted mean of |h - h_exact| over [-6, 10], as the case's, which takes the tank -6 .. 10) and the front error
(the 1e-3 m crossing against its exact 5.967 m), dx 0.05 / 0.025 / 0.0125.

    python bench/studies/sw_moments_1d.py [--dx 0.05 0.025 0.0125] [--seed 0] [--h-factor 1.3] [--jitter 0.3] [--hv 0.3]
                                  [--unweighted] [--mu 1e-4] [--stoker]
"""

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from linear_consistent_1d import corrected  # noqa: E402

G = 9.81
L = 40.0
H_DRY = 1e-6


def line(dx, jitter, hv, hf, seed):
    n = int(round(L / dx))
    rng = np.random.default_rng(seed)
    x = -L / 2 + (np.arange(n) + 0.5) * dx + rng.uniform(-jitter, jitter, n) * dx
    x = np.sort(x)
    gaps = np.diff(np.concatenate([x, [x[0] + L]]))
    w = 0.5 * (gaps + np.roll(gaps, 1))  # periodic Voronoi lengths
    return x, w, hf * dx * (1.0 + hv * rng.uniform(-1.0, 1.0, n))


def operator(x, w, h, moments, weighted=True, mu=0.0):
    """Directed pairs (i, j), both ways: I, J, x_ji (minimum image), A_ij (antisymmetric, from
    linear_consistent_1d.corrected: rows only, or rows and first moments) and the renormalised slope weights S_ij
    (sum_j S_ij (f_j - f_i) is exact for linear f); the largest row and moment residuals."""
    I, J, X, A, g, B, res_rows, res_moments = corrected(x, w, h, 1 if moments else 0, L, weighted, mu)
    II, JJ = np.concatenate([I, J]), np.concatenate([J, I])
    XX, AA = np.concatenate([X, -X]), np.concatenate([A, -A])
    S = B[II] * np.concatenate([g, -g]) * w[JJ]  # renormalised strong-form slope weights
    return II, JJ, XX, AA, S, res_rows, res_moments


def superbee(c, D):
    Du = 2.0 * c - D

    def mm(a, b):
        return np.where(a * b > 0, np.sign(a) * np.minimum(np.abs(a), np.abs(b)), 0.0)

    a, b = mm(2.0 * Du, D), mm(Du, 2.0 * D)
    return np.where(np.abs(b) > np.abs(a), b, a)


def rates(hq, ops, w, n):
    I, J, X, A, S = ops
    h, q = hq
    wet = h > H_DRY
    u = np.where(wet, q / np.where(wet, h, 1.0), 0.0)
    sh = np.zeros(n)
    su = np.zeros(n)
    np.add.at(sh, I, S * (h[J] - h[I]))
    np.add.at(su, I, S * (u[J] - u[I]))
    both = wet[I] & wet[J]
    dh = np.clip(superbee(sh[I] * X, h[J] - h[I]), -2 * h[I], 2 * h[I])
    dhr = np.clip(superbee(sh[J] * X, h[J] - h[I]), -2 * h[J], 2 * h[J])
    hL = np.where(both, h[I] + 0.5 * dh, h[I])
    hR = np.where(both, h[J] - 0.5 * dhr, h[J])
    uL = np.where(both, u[I] + 0.5 * superbee(su[I] * X, u[J] - u[I]), u[I])
    uR = np.where(both, u[J] - 0.5 * superbee(su[J] * X, u[J] - u[I]), u[J])
    hL, hR = np.maximum(hL, 0.0), np.maximum(hR, 0.0)
    uL, uR = np.where(hL > H_DRY, uL, 0.0), np.where(hR > H_DRY, uR, 0.0)
    nrm = np.sign(A)  # the flux along the pair gradient's direction (1-D: its sign)
    lam = np.maximum(np.abs(uL) + np.sqrt(G * hL), np.abs(uR) + np.sqrt(G * hR))
    FhL, FhR = hL * uL, hR * uR
    FqL, FqR = hL * uL * uL + 0.5 * G * hL * hL, hR * uR * uR + 0.5 * G * hR * hR
    Gh = 0.5 * (FhL + FhR) * nrm - 0.5 * lam * (hR - hL)
    Gq = 0.5 * (FqL + FqR) * nrm - 0.5 * lam * (hR * uR - hL * uL)
    dh_dt = np.zeros(n)
    dq_dt = np.zeros(n)
    np.add.at(dh_dt, I, -w[J] * 2.0 * Gh * np.abs(A))
    np.add.at(dq_dt, I, -w[J] * 2.0 * Gq * np.abs(A))
    bound = np.zeros(n)
    np.add.at(bound, I, 2.0 * w[J] * np.abs(A) * lam)
    return np.array([dh_dt, dq_dt]), bound.max()


def ritter(dx, jitter, hv, hf, seed, moments, t_end=1.0, weighted=True, mu=0.0, hr=0.0):
    """The dam break from h = 1 (x < 0) onto hr (0: Ritter's dry bed, to t = 1; > 0: Stoker's wet bed, to t = 1.5):
    (h_l1, signed front error (Ritter) or the middle-state velocity error (Stoker), residuals)."""
    x, w, h_sm = line(dx, jitter, hv, hf, seed)
    n = len(x)
    I, J, X, A, S, r_rows, r_mom = operator(x, w, h_sm, moments, weighted, mu)
    ops = (I, J, X, A, S)
    U = np.array([np.where(x < 0.0, 1.0, hr), np.zeros(n)])
    t = 0.0
    while t < t_end - 1e-12:
        k1, b = rates(U, ops, w, n)
        dt = min(0.45 / b, t_end - t)
        U1 = U + dt * k1
        U1[0] = np.maximum(U1[0], 0.0)
        k2, _ = rates(U1, ops, w, n)
        U = 0.5 * (U + U1 + dt * k2)
        U[0] = np.maximum(U[0], 0.0)
        t += dt
    c0 = np.sqrt(G)
    xi = x / t
    if hr > 0:  # Stoker: the library's exact solution and middle state, errors over its tank [-6, 6]
        from warp_sph_schemes.shallow_water.cases import dam_break_exact, stoker_middle_state

        he, _ = dam_break_exact(x, t, 1.0, hr, 0.0, G)
        zone = (x >= -6.0) & (x <= 6.0)
        hm, um, Sh = stoker_middle_state(1.0, hr, G)
        tail = (um - np.sqrt(G * hm)) * t
        mid = (x >= tail + 0.2 * (Sh * t - tail)) & (x <= tail + 0.8 * (Sh * t - tail))
        um_run = np.sum(w[mid] * U[1][mid] / U[0][mid]) / np.sum(w[mid])  # the mean velocity, as the case's
        return (float(np.sum(w[zone] * np.abs(U[0] - he)[zone]) / np.sum(w[zone])), float(um_run / um - 1.0),
                r_rows, r_mom)
    he = np.where(xi < -c0, 1.0, np.where(xi < 2 * c0, (2 * c0 - xi) ** 2 / (9 * G), 0.0))
    zone = (x >= -6.0) & (x <= 10.0)
    h_l1 = float(np.sum(w[zone] * np.abs(U[0] - he)[zone]) / np.sum(w[zone]))
    o = np.argsort(x)
    xs, hs = x[o], U[0][o]
    inside = (xs > 0) & (xs < 10)
    k = np.nonzero((hs > 1e-3) & inside)[0].max()
    front = xs[k] + (hs[k] - 1e-3) * (xs[k + 1] - xs[k]) / (hs[k] - hs[k + 1]) if hs[k + 1] < hs[k] else xs[k]
    exact = 2 * c0 - 3 * np.sqrt(G * 1e-3)
    return h_l1, float((front - exact) / exact), r_rows, r_mom


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dx", type=float, nargs="+", default=[0.05, 0.025, 0.0125])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--h-factor", type=float, default=1.3)
    ap.add_argument("--jitter", type=float, default=0.3)
    ap.add_argument("--hv", type=float, default=0.3)
    ap.add_argument("--unweighted", action="store_true",
                    help="the correction psi_ij [q_i - q_j + (Q_i + Q_j) x_ji] (w_i w_j-weighted norm)")
    ap.add_argument("--mu", type=float, default=0.0,
                    help="> 0: the moments in regularised least squares ((K + mu diag K) y = r), then the rows exactly")
    ap.add_argument("--stoker", action="store_true", help="the wet-bed dam break onto 0.5 m, to t = 1.5")
    a = ap.parse_args()
    case = dict(hr=0.5, t_end=1.5) if a.stoker else {}
    for moments in (False, True):
        out = [ritter(dx, a.jitter, a.hv, a.h_factor, a.seed, moments, weighted=not a.unweighted, mu=a.mu, **case)
               for dx in a.dx]
        e = [o[0] for o in out]
        order = np.log(e[0] / e[-1]) / np.log(a.dx[0] / a.dx[-1]) if len(e) > 1 else float("nan")
        name = "rows + first moments" if moments else "rows only"
        second = "middle velocity (signed) " if a.stoker else "front (signed) "
        print(f"{name:22s} h_l1 " + " / ".join(f"{v:.4g}" for v in e) + f" (order {order:.2f}); " + second
              + " / ".join(f"{o[1]:+.4f}" for o in out) + "; constraint residuals (rows, moments) "
              + " ".join(f"{o[2]:.0e},{o[3]:.0e}" for o in out), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
