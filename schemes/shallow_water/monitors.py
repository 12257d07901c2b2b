"""The shallow-water scheme's accuracy monitors (warp_sph/run/monitors.py, docs/monitors.md): where the domain is
closed (walls or periodic), mass, the energy sum w h (u^2/2 + g (h/2 + Z)) (the entropy of the equations: a shock
only dissipates it) and, where part of the bed starts dry, the wet front against the fastest signal of the initial
state."""

import numpy as np

from warp_sph.plugin import Monitor

#: the bounds: the relative mass drift of a closed domain (round-off) and the relative growth of its energy (a
#: second-order reconstruction is not entropy-stable to round-off: a margin)
SW_MASS_DRIFT = {"float64": 1e-10, "float32": 1e-4}
SW_ENERGY_GROWTH = 1e-3
#: the front is where the depth exceeds this fraction of the initial largest depth: the film of a few h_dry that a
#: first-order flux smears ahead of a dry-bed front in its first steps (measured: 1.3 margins past the reach at
#: t = 0.05 on the Ritter lattice, 0.2 above 1e-3 h0) is not a front
FRONT_DEPTH = 1e-3


def sw_monitors(setup, dtype: str, signal) -> list:
    """The monitors of a set-up (none where a boundary lets water in or out)."""
    if not (setup.periodic or (setup.left == "wall" and setup.right == "wall")):
        return []
    out = [Monitor("mass", "mass", "drift", SW_MASS_DRIFT[dtype], f"closed domain: sum w h is conserved ({dtype})"),
           Monitor("energy", "energy", "growth", SW_ENERGY_GROWTH,
                   "the energy is the equations' entropy: it may only fall (relative to its initial value)")]
    if signal is not None:
        out.append(Monitor("front_speed", "front_excess", "above", 1.0,
                           "no wave outruns max(|u| + 2 sqrt(g h)) + sqrt(2 g dZ) of the initial state (the Ritter "
                           "front's 2 sqrt(g h0)): the water's edge (depth > 1e-3 h0) within that reach plus 2 "
                           "h_max + dx"))
    return out


def initial_signal(setup, g: float, h_dry: float):
    """(initial wet extent lo, hi; the fastest signal; the margin 2 h_max + dx; the front's depth), or None where no
    particle started dry (or none wet)."""
    wet = setup.h > h_dry
    if wet.all() or not wet.any():
        return None
    u = setup.q[wet] / setup.h[wet]
    speed = float(np.max(np.abs(u) + 2 * np.sqrt(g * setup.h[wet])) + np.sqrt(2 * g * np.ptp(setup.Z)))
    dx = float(np.ptp(setup.x)) / max(len(setup.x) - 1, 1)
    return (float(setup.x[wet].min()), float(setup.x[wet].max()), speed, 2 * float(setup.ell.max()) + dx,
            FRONT_DEPTH * float(setup.h.max()))


def front_excess(signal, x, h, t: float) -> dict:
    """How far the water (depth above FRONT_DEPTH h0) reaches past where any wave of the initial state could have
    carried it by t, in margins (front_excess: <= 1 in every exact solution); NaN where nothing started dry."""
    if signal is None:
        return {"front_excess": float("nan")}
    lo, hi, speed, margin, depth = signal
    x_wet = x[h > depth]
    if x_wet.size == 0:
        return {"front_excess": 0.0}
    return {"front_excess": max(0.0, x_wet.max() - hi - speed * t, lo - speed * t - x_wet.min()) / margin}
