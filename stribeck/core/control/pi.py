"""PI velocity controller, used for identification."""

from numba import njit

from stribeck.core.control.clamp import clamp, integrate


@njit(cache=True)
def pi_step(e, integ, kp, ki, i_max, dt):
    """Error ``e`` [rps] -> (u [A], next integral [A])."""
    u_unsat = kp * e + integ
    return clamp(u_unsat, i_max), integrate(integ, ki, e, dt, u_unsat, i_max)
