"""Open loop: the current command is the current reference ``u_ref`` [A], clamped."""

from numba import njit

from stribeck.core.control.clamp import clamp


@njit(cache=True)
def open_loop_step(u_ref, i_max):
    """``u_ref`` [A] -> u [A]."""
    return clamp(u_ref, i_max)
