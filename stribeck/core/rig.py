"""The nominal rig as a pure step function: (state, input, parameters) -> next state.

One rigid inertia, J' * d(omega)/dt = u - F(omega), semi-implicit Euler at dt, Karnopp
sticking inside |omega| < band, inelastic hard end stops. Compiled with numba (see
``stribeck/core/loop.py`` for why); ``rig_step.py_func`` is the same code run by the interpreter.

Plant parameter vector ``plant`` (float64[4]): dt [s], J' [A per rps/s], Karnopp band [rps],
end stop [rev].
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from stribeck.core.params import RigParams

P_DT, P_JPRIME, P_BAND, P_STOP = 0, 1, 2, 3


def plant_vector(rig: RigParams) -> np.ndarray:
    """The plant parameter vector of ``rig`` for the compiled loop."""
    return np.array([rig.dt_s, rig.J_prime_A_per_rps2, rig.karnopp_band_rps, rig.stroke_rev])


@njit(cache=True)
def friction_A(omega, fp):
    """Asymmetric Tustin friction [A] at ``omega`` [rps]; ``fp`` as in stribeck.core.friction.base."""
    if omega > 0.0:
        return fp[1] + (fp[0] - fp[1]) * _gauss(omega / fp[2]) + fp[3] * omega
    if omega < 0.0:
        return -(fp[5] + (fp[4] - fp[5]) * _gauss(omega / fp[6])) + fp[7] * omega
    return 0.0


@njit(cache=True)
def _gauss(r):
    # exp(-r^2) is exactly 0.0 in float64 beyond r^2 = 745.2; skip the call there.
    r2 = r * r
    return 0.0 if r2 > 746.0 else math.exp(-r2)


@njit(cache=True)
def rig_step(theta, omega, u, fp, plant):
    """One step from (theta [rev], omega [rps]) under current ``u`` [A].

    Returns (theta_next [rev], omega_next [rps], friction [A] acting during the step).
    """
    dt = plant[P_DT]
    if abs(omega) < plant[P_BAND]:
        f_s = fp[0] if u >= 0.0 else fp[4]
        if abs(u) <= f_s:
            omega_next = 0.0  # stuck: static friction balances u exactly
            friction = u
        else:
            friction = f_s if u > 0.0 else -f_s  # breaking away
            omega_next = omega + dt * (u - friction) / plant[P_JPRIME]
    else:
        friction = friction_A(omega, fp)
        omega_next = omega + dt * (u - friction) / plant[P_JPRIME]
    theta_next = theta + dt * omega_next
    stop = plant[P_STOP]
    if theta_next > stop:
        theta_next = stop
        if omega_next > 0.0:
            omega_next = 0.0
    elif theta_next < -stop:
        theta_next = -stop
        if omega_next < 0.0:
            omega_next = 0.0
    return theta_next, omega_next, friction
