"""LuGre-observer compensator (``lugre``; Canudas de Wit, Olsson, Astrom, Lischinsky 1995):
the NFL's outer loop with the network replaced by an observer of the bristle deflection z,

    dz/dt = omega - sigma0*|omega|*z/g(omega),  g = F_C + (F_S - F_C)*exp(-(omega/omega_s)^2)
    F_hat = sigma0*z + sigma1*exp(-(omega/omega_s)^2)*dz/dt + F_v*omega

driven by the measured velocity. Static parameters (F_C, F_S, omega_s, F_v) from the
identification's curve, sigma0 and sigma1 from the presliding test
(:mod:`stribeck.core.experiments.presliding`). The damping fades with speed over omega_s, as the
stand-in's does (a constant sigma1 makes LuGre inject energy at speed). The observer is
integrated exactly over each step at constant omega (stable however stiff sigma0 is).
"""

import math

from numba import njit

from stribeck.core.control.vectors import C_FC, C_FS, C_FV, C_SIGMA0, C_SIGMA1, C_WS, S_Z


@njit(cache=True)
def lugre_f_hat(cp, cs, w, dt):
    """The friction estimate [A] at velocity ``w`` [rps]; advances the observer by ``dt`` [s]."""
    s0 = cp[C_SIGMA0]
    r = w / cp[C_WS]
    e = math.exp(-r * r)
    g = cp[C_FC] + (cp[C_FS] - cp[C_FC]) * e
    z = cs[S_Z]
    zdot = w - s0 * abs(w) * z / g
    f = s0 * z + cp[C_SIGMA1] * e * zdot + cp[C_FV] * w
    a = s0 * abs(w) / g
    if a * dt < 1e-12:
        cs[S_Z] = z + dt * w
    else:
        z_ss = g / s0 if w > 0.0 else -g / s0
        cs[S_Z] = z_ss + (z - z_ss) * math.exp(-a * dt)
    return f
