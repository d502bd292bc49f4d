"""NFL: nonlinear feedback linearisation, eq. (3.2) as the datasheet reads it.

u = J_hat * [d(omega_d)/dt + kv*(omega_d - omega) + kp*(theta_d - theta)] + F_hat(omega_k, omega_{k-1})
"""

from numba import njit

from stribeck.core.control.clamp import clamp


@njit(cache=True)
def nfl_step(e_omega, e_theta, domega_ref, f_hat, kp, kv, J_hat, i_max):
    """Velocity error [rps], position error [rev], reference acceleration [rps/s],
    friction estimate [A] -> u [A]."""
    return clamp(J_hat * (domega_ref + kv * e_omega + kp * e_theta) + f_hat, i_max)
