"""taylor_green_3d: kinetic and Tait elastic energy at t = 1 and t = 2 (is the [1, 2] window's excess kinetic-energy
loss, 5 % of the DNS's 6.0e-4 at 64^3-192^3, energy stored in the density field?). Both per rho0 (2 pi)^3."""
import sys
import numpy as np
import warp_sph
from warp_sph_schemes.wcsph.cases3d import TWO_PI



def elastic(m, rho, c0, gamma, rho0=1.0):
    # sum m e(rho), e = int_rho0^rho p / rho'^2 drho' for p = B ((rho / rho0)^gamma - 1), B = rho0 c0^2 / gamma
    B, k = rho0 * c0**2 / gamma, gamma - 1.0
    e = B * ((rho**k - rho0**k) / (k * rho0**gamma) + 1.0 / rho - 1.0 / rho0)
    return float(np.sum(m * e)) / TWO_PI**3


for n in map(int, sys.argv[1:]):
    for t in (1.0, 2.0):
        r = warp_sph.simulate("taylor_green_3d", dx=TWO_PI / n, t_end=t, diag_every=50)
        f = r.fields
        ek = 0.5 * float(np.sum(f["mass"] * np.sum(f["velocity"] ** 2, axis=1))) / TWO_PI**3
        print(f"n {n} t {r.time:.4f} E_k {ek:.8f} E_el {elastic(f['mass'], f['density'], r.params['c0'], r.params['gamma']):.8f}", flush=True)
