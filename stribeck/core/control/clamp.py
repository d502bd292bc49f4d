"""Current clamp and the anti-windup rule shared by the integrating controllers."""

from numba import njit


@njit(cache=True)
def clamp(u, i_max):
    """``u`` [A] limited to +-``i_max`` [A]."""
    if u > i_max:
        return i_max
    if u < -i_max:
        return -i_max
    return u


@njit(cache=True)
def integrate(integ, ki, e, dt, u_unsat, i_max):
    """Forward-Euler integral state [A]; frozen while the clamp is active and the error
    would drive the output further into it (conditional integration)."""
    if abs(u_unsat) > i_max and e * u_unsat > 0.0:
        return integ
    return integ + dt * ki * e
