"""What the nominal loop (:mod:`core.loop`) and the stand-in's kernel
(:mod:`core.standin.kernel`) share, one level below both: the controllers' step and the
parameter registers. Compiled with numba, cached on disk."""

from __future__ import annotations

from numba import njit

from core.control.nfl import nfl_step
from core.control.open_loop import open_loop_step
from core.control.pi import pi_step
from core.control.pid import pid_step


@njit(cache=True)
def controller_step(ckind, cp, e, e_theta, dw_ref, fh, integ, filt, u_ref, dt):
    """The chosen controller's command: velocity error ``e`` [rps], position error
    ``e_theta`` [rev], reference acceleration [rps/s], friction estimate ``fh`` [A],
    integral and filter states [A], open-loop reference ``u_ref`` [A] ->
    (u [A], integral [A], filter state [A])."""
    if ckind == 3:
        return nfl_step(e, e_theta, dw_ref, fh, cp[0], cp[4], cp[5], cp[6]), integ, filt
    if ckind == 2:
        return pid_step(e, integ, filt, cp[0], cp[1], cp[2], cp[3], cp[6], dt)
    if ckind == 1:
        u, integ = pi_step(e, integ, cp[0], cp[1], cp[6], dt)
        return u, integ, filt
    return open_loop_step(u_ref, cp[6]), integ, filt


@njit(cache=True)
def registers(plant, fp, cp, W1, W2, rp):
    """The loop's parameter arrays as tuples (registers): LLVM cannot prove that the arrays
    do not alias a block's output and would reload them on every step otherwise."""
    return (
        (plant[0], plant[1], plant[2], plant[3]),
        (fp[0], fp[1], fp[2], fp[3], fp[4], fp[5], fp[6], fp[7]),
        (cp[0], cp[1], cp[2], cp[3], cp[4], cp[5], cp[6]),
        ((W1[0, 0], W1[0, 1]), (W1[1, 0], W1[1, 1]), (W1[2, 0], W1[2, 1])),
        (W2[0], W2[1], W2[2]),
        (rp[0], rp[1], rp[2], rp[3]),
    )
