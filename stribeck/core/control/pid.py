"""PID on the velocity error with a filtered derivative, D(s) = kd*s / (1 + s/n).

Discrete form (forward Euler, as Simulink's default discrete PID): the filter state f
tracks kd*e, D = n*(kd*e - f), f' = f + dt*D; the integral is forward Euler.
"""

from numba import njit

from stribeck.core.control.clamp import clamp, integrate


@njit(cache=True)
def pid_step(e, integ, filt, kp, ki, kd, n, i_max, dt):
    """Error ``e`` [rps] -> (u [A], next integral [A], next filter state [A])."""
    d = n * (kd * e - filt)
    u_unsat = kp * e + integ + d
    return clamp(u_unsat, i_max), integrate(integ, ki, e, dt, u_unsat, i_max), filt + dt * d
