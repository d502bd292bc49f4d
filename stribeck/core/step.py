"""What the nominal loop (:mod:`stribeck.core.loop`) and the stand-in's kernel
(:mod:`stribeck.core.standin.kernel`) share, one level below both: the controllers' step and the
parameter registers. Compiled with numba, cached on disk."""

from __future__ import annotations

import math

from numba import njit

from stribeck.core.control.adaptive import adaptive_f_hat, after_command
from stribeck.core.control.lugre import lugre_f_hat
from stribeck.core.control.nfl import nfl_step
from stribeck.core.control.open_loop import open_loop_step
from stribeck.core.control.pi import pi_step
from stribeck.core.control.pid import pid_step
from stribeck.core.network.model import f_hat


@njit(cache=True, inline="always")
def friction_estimate(ckind, cp, cs, w, w_prev, W1, W2, dt):
    """F_hat [A] at the velocity the controller sees, ``w`` [rps] (``w_prev`` one step earlier):
    the network (W1, W2) for most controllers, with the adapted output weights in ``cs`` for
    nfl_adaptive (which adapts them here), the LuGre observer in ``cs`` for lugre."""
    if ckind == 4:
        return adaptive_f_hat(cp, cs, w, w_prev, W1, dt)
    if ckind == 5:
        return lugre_f_hat(cp, cs, w, dt)
    return f_hat(w, w_prev, W1, W2)


@njit(cache=True, inline="always")
def controller_step(ckind, cp, cs, e, e_theta, dw_ref, fh, integ, filt, u_ref, dt):
    """The chosen controller's command: velocity error ``e`` [rps], position error
    ``e_theta`` [rev], reference acceleration [rps/s], friction estimate ``fh`` [A],
    integral and filter states [A], open-loop reference ``u_ref`` [A] ->
    (u [A], integral [A], filter state [A]). ``cs``: the controller state vector
    (:mod:`stribeck.core.control.vectors`), advanced in place by the adaptive NFL."""
    if ckind == 4:
        u = nfl_step(e, e_theta, dw_ref, fh, cp[0], cp[4], cp[5], cp[6])
        after_command(cp, cs, u)
        return u, integ, filt
    if ckind == 5:
        return nfl_step(e, e_theta, dw_ref, fh, cp[0], cp[4], cp[5], cp[6]), integ, filt
    if ckind == 3:
        return nfl_step(e, e_theta, dw_ref, fh, cp[0], cp[4], cp[5], cp[6]), integ, filt
    if ckind == 2:
        return pid_step(e, integ, filt, cp[0], cp[1], cp[2], cp[3], cp[6], dt)
    if ckind == 1:
        u, integ = pi_step(e, integ, cp[0], cp[1], cp[6], dt)
        return u, integ, filt
    return open_loop_step(u_ref, cp[6]), integ, filt


@njit(cache=True)
def cogging_feed_forward(cp, theta):
    """The cogging feed-forward [A] at the measured motor angle ``theta`` [rev] (0 when off)."""
    if cp[32] == 0.0:
        return 0.0
    return cp[32] * math.sin(2.0 * math.pi * cp[33] * theta + cp[34])


@njit(cache=True)
def registers(plant, fp, cp, W1, W2, rp):
    """The loop's parameter arrays as tuples (registers): LLVM cannot prove that the arrays
    do not alias a block's output and would reload them on every step otherwise."""
    # fmt: off
    return (
        (plant[0], plant[1], plant[2], plant[3]),
        (fp[0], fp[1], fp[2], fp[3], fp[4], fp[5], fp[6], fp[7]),
        (cp[0], cp[1], cp[2], cp[3], cp[4], cp[5], cp[6], cp[7], cp[8], cp[9], cp[10], cp[11], cp[12], cp[13],
         cp[14], cp[15], cp[16], cp[17], cp[18], cp[19], cp[20], cp[21], cp[22], cp[23], cp[24], cp[25], cp[26],
         cp[27], cp[28], cp[29], cp[30], cp[31], cp[32], cp[33], cp[34]),
        ((W1[0, 0], W1[0, 1]), (W1[1, 0], W1[1, 1]), (W1[2, 0], W1[2, 1])),
        (W2[0], W2[1], W2[2]),
        (rp[0], rp[1], rp[2], rp[3]),
    )
    # fmt: on
