"""A 1-D finite-volume MUSCL reference for the Ritter front (docs/validation.md §1.3): which limiter, on which
variable, lets the thin tip of a dry-bed dam break keep up with the exact solution. Not SPH: cell averages on a
uniform grid, HLL with the dry-bed front speeds (Toro 2001), SSP-RK2 at CFL 0.45, walls at -6 and 10, h_l = 1,
dam at 0, t = 1. The front is where the depth falls through 1e-3 m (interpolated), against the exact position
of that depth, 2 sqrt(g) - 3 sqrt(g 1e-3); the error is relative to the distance it travelled, as the SPH case's
front_error.

    python bench/validation/fv_ritter.py                        # every row of the docs (numpy, ~1 min)
    python bench/validation/fv_ritter.py --depth superbee --velocity mc
"""

import argparse

import numpy as np

G = 9.81
H_DRY = 1e-6
THRESHOLD = 1e-3


def minmod(a, b):
    return np.where(a * b > 0, np.sign(a) * np.minimum(np.abs(a), np.abs(b)), 0.0)


def mc(a, b):
    r = np.minimum(np.minimum(2 * np.abs(a), 2 * np.abs(b)), 0.5 * np.abs(a + b))
    return np.where(a * b > 0, np.sign(a) * r, 0.0)


def van_leer(a, b):
    return np.where(a * b > 0, 2 * a * b / np.where(a + b == 0, 1.0, a + b), 0.0)


def superbee(a, b):
    r = np.maximum(np.minimum(2 * np.abs(a), np.abs(b)), np.minimum(np.abs(a), 2 * np.abs(b)))
    return np.where(a * b > 0, np.sign(a) * r, 0.0)


LIMITERS = {"minmod": minmod, "mc": mc, "van_leer": van_leer, "superbee": superbee}
#: the reconstructed depth variable -> (from h, back to h)
DEPTH_VARIABLES = {"h": (lambda h: h, lambda a: a), "celerity": (lambda h: np.sqrt(G * h), lambda a: a * a / G)}


def hll(hL, uL, hR, uR):
    cL, cR = np.sqrt(G * hL), np.sqrt(G * hR)
    sL = np.minimum(uL - cL, uR - cR)
    sR = np.maximum(uL + cL, uR + cR)
    sL = np.where(hL <= H_DRY, uR - 2 * cR, sL)  # the dry-bed front speeds
    sR = np.where(hR <= H_DRY, uL + 2 * cL, sR)
    FL = np.array([hL * uL, hL * uL * uL + 0.5 * G * hL * hL])
    FR = np.array([hR * uR, hR * uR * uR + 0.5 * G * hR * hR])
    UL, UR = np.array([hL, hL * uL]), np.array([hR, hR * uR])
    width = np.where(sR - sL > 0, sR - sL, 1.0)
    Fm = (sR * FL - sL * FR + sL * sR * (UR - UL)) / width
    return np.where(sL >= 0, FL, np.where(sR <= 0, FR, Fm)), np.maximum(np.abs(sL), np.abs(sR))


def run(dx, depth_limiter="mc", velocity_limiter=None, variable="h", first_order_wet_dry=True, t_end=1.0,
        cfl=0.45):
    """Front error of the 1-D MUSCL scheme at resolution dx."""
    lim_h = LIMITERS[depth_limiter]
    lim_u = LIMITERS[velocity_limiter or depth_limiter]
    to_a, to_h = DEPTH_VARIABLES[variable]
    x = np.arange(-6.0 + dx / 2, 10.0, dx)
    h = np.where(x < 0, 1.0, 0.0)
    q = np.zeros_like(h)

    def rates(h, q):
        u = np.where(h > H_DRY, q / np.maximum(h, 1e-300), 0.0)
        a = to_a(h)
        ap, up = np.pad(a, 1, mode="edge"), np.pad(u, 1, mode="edge")
        sa = lim_h(ap[1:-1] - ap[:-2], ap[2:] - ap[1:-1])
        su = lim_u(up[1:-1] - up[:-2], up[2:] - up[1:-1])
        aL, aR = a[:-1] + 0.5 * sa[:-1], a[1:] - 0.5 * sa[1:]
        uL, uR = u[:-1] + 0.5 * su[:-1], u[1:] - 0.5 * su[1:]
        if first_order_wet_dry:
            wd = (h[:-1] <= H_DRY) | (h[1:] <= H_DRY)
            aL, aR = np.where(wd, a[:-1], aL), np.where(wd, a[1:], aR)
            uL, uR = np.where(wd, u[:-1], uL), np.where(wd, u[1:], uR)
        F, lam = hll(to_h(np.maximum(aL, 0.0)), uL, to_h(np.maximum(aR, 0.0)), uR)
        walls = (np.array([[0.0], [0.5 * G * h[0] ** 2]]), np.array([[0.0], [0.5 * G * h[-1] ** 2]]))
        F = np.concatenate([walls[0], F, walls[1]], axis=1)
        return -(F[:, 1:] - F[:, :-1]) / dx, lam.max()

    t = 0.0
    while t < t_end - 1e-12:
        d, lam = rates(h, q)
        dt = min(cfl * dx / lam, t_end - t)
        h1, q1 = np.maximum(h + dt * d[0], 0.0), q + dt * d[1]
        d1, _ = rates(h1, q1)
        h, q = np.maximum(0.5 * (h + h1 + dt * d1[0]), 0.0), 0.5 * (q + q1 + dt * d1[1])
        t += dt
    k = np.nonzero(h > THRESHOLD)[0].max()
    front = x[k] + (h[k] - THRESHOLD) * (x[k + 1] - x[k]) / (h[k] - h[k + 1])
    exact = (2 * np.sqrt(G) - 3 * np.sqrt(G * THRESHOLD)) * t
    return abs(front - exact) / exact


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--depth", choices=list(LIMITERS), help="limiter on the depth variable (default: every row)")
    ap.add_argument("--velocity", choices=list(LIMITERS), help="limiter on u (default: the depth's)")
    ap.add_argument("--variable", choices=list(DEPTH_VARIABLES), default="h")
    ap.add_argument("--reconstruct-wet-dry", action="store_true", help="MUSCL also at pairs with a dry side")
    ap.add_argument("--dx", type=float, nargs="+", default=[0.05, 0.025, 0.0125])
    a = ap.parse_args()
    rows = [(a.depth, a.velocity, a.variable, not a.reconstruct_wet_dry)] if a.depth else [
        ("minmod", None, "h", True), ("mc", None, "h", True), ("van_leer", None, "h", True),
        ("superbee", None, "h", True), ("superbee", "mc", "h", True), ("mc", "superbee", "h", True),
        ("mc", None, "celerity", True), ("mc", None, "h", False)]
    print("front_error (relative) at dx " + " / ".join(f"{d:g}" for d in a.dx))
    for depth, vel, var, wd in rows:
        errs = [run(d, depth, vel, var, wd) for d in a.dx]
        label = f"{depth} on {var}, {vel or depth} on u" + ("" if wd else ", MUSCL at wet/dry pairs too")
        print(f"  {label:48s} " + " / ".join(f"{100 * e:.2f} %" for e in errs), flush=True)


if __name__ == "__main__":
    main()
