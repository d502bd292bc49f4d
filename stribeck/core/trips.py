"""The protective trips, compiled, in two forms:

- the guard (:func:`guard_sample`), inside the block step of both kernels (:func:`stribeck.core.loop.run_block`,
  :func:`stribeck.core.standin.kernel.standin_block`): each sample is checked as it is stepped, so a trip
  acts at the sample that crosses a limit, not at the end of its block (at max speed a block
  is 1 s: an open-loop run tripped at 129 rps for a 30 rps limit);
- :func:`scan_block`, one pass over a finished run's samples for every check (the sweeps and
  comparisons that score whole runs offline).

Both check non-finite numbers, overspeed, travel beyond the soft limit moving outward, end stop
contact, following error and net time at the current clamp. :func:`track_start_zone_m` says
where Track may start a reference without it running the carriage past the soft limit."""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def scan_block(
    w: np.ndarray,
    u: np.ndarray,
    theta: np.ndarray,
    x: np.ndarray,
    fhat: np.ndarray,
    err: np.ndarray,
    travel_limit_m: float,
    stroke_rev: float,
    follow_rps: float,
    i_max_A: float,
    follow_carry: int,
    sat_carry: int,
) -> tuple:
    """Per block: (all finite, max |omega| [rps], moved outward beyond the soft travel limit,
    touched an end stop, longest run of |error| > follow_rps counting ``follow_carry`` samples
    before the block [samples], that run at the block's end, the largest net count of samples
    at the clamp |u| >= i_max_A (up one at the clamp, down one off it, floored at 0, from
    ``sat_carry``), that count at the block's end)."""
    finite = True
    w_max = 0.0
    outward = False
    end_stop = False
    run, longest = follow_carry, follow_carry
    s, peak = sat_carry, 0
    for k in range(w.size):
        wk, uk, xk, th = w[k], u[k], x[k], theta[k]
        if not (math.isfinite(wk) and math.isfinite(uk) and math.isfinite(th) and math.isfinite(fhat[k])):
            finite = False
        a = abs(wk)
        if a > w_max:
            w_max = a
        if abs(xk) > travel_limit_m and xk * wk > 0:
            outward = True
        if abs(th) >= stroke_rev:
            end_stop = True
        if abs(err[k]) > follow_rps:
            run += 1
            if run > longest:
                longest = run
        else:
            run = 0
        if abs(uk) >= i_max_A:
            s += 1
        elif s > 0:
            s -= 1
        if s > peak:
            peak = s
    return finite, w_max, outward, end_stop, longest, run, peak, s


# The guard: the same checks inside the compiled block step, at each sample, so a trip acts at
# the sample that crosses a limit (current zero from it on) instead of after the block. One
# float64 vector holds the limits (set between blocks by the loop's owner) and the state the
# kernel carries from block to block; all zeros: off (offline runs, sweeps, the tests' oracles).
(
    G_ON,
    G_ARMED,
    G_FOLLOW,
    G_OVERSPEED_RPS,
    G_TRAVEL_M,
    G_M_PER_REV,
    G_STROKE_REV,
    G_FOLLOW_RPS,
    G_FOLLOW_S,
    G_I_MAX_A,
    G_SAT_S,
    G_RUN,
    G_SAT,
    G_CODE,
    G_K,
    G_VALUE,
) = range(16)
"""G_ON: the non-finite check; G_ARMED: the motion trips (overspeed, travel, end stop, clamp
time); G_FOLLOW: the following error too (closed loop only); limits in [rps], [m], [m/rev],
[rev], [s], [A]; then the state: the |error| run and the net clamp count [samples], the trip's
code (TRIP_*, 0: none; latched until the owner clears it), its step and its value"""
N_GUARD = 16
TRIP_NONE, TRIP_NON_FINITE, TRIP_OVERSPEED, TRIP_TRAVEL, TRIP_END_STOP, TRIP_FOLLOWING, TRIP_SATURATION = range(7)
TRIP_REASONS = {
    TRIP_NON_FINITE: "non_finite",
    TRIP_OVERSPEED: "overspeed",
    TRIP_TRAVEL: "travel_limit",
    TRIP_END_STOP: "travel_limit",
    TRIP_FOLLOWING: "following_error",
    TRIP_SATURATION: "saturation",
}
"""the trip reason each code reports"""


@njit(cache=True, inline="always")
def guard_limits(g):
    """The guard's limits as a tuple (registers for the block's loop)."""
    return (
        g[G_ON] != 0.0,
        g[G_ARMED] != 0.0,
        g[G_FOLLOW] != 0.0,
        g[G_OVERSPEED_RPS],
        g[G_TRAVEL_M],
        g[G_M_PER_REV],
        g[G_STROKE_REV],
        g[G_FOLLOW_RPS],
        g[G_FOLLOW_S],
        g[G_I_MAX_A],
        g[G_SAT_S],
    )


@njit(cache=True, inline="always")
def guard_sample(gl, follow_on, run, sat, theta, omega, theta_c, u, fh, err, dt):
    """One sample's checks, in the order of the trips' priority: angle ``theta`` [rev] and
    velocity ``omega`` [rps] as sensed, carriage angle ``theta_c`` [rev], command ``u`` [A],
    F_hat ``fh`` [A], velocity error ``err`` [rps]; ``run``, ``sat``: the counts before it
    [samples]. Returns (trip code, its value, run, sat)."""
    _, armed, _, w_lim, x_lim, m_per_rev, stroke, e_lim, e_s, i_max, sat_s = gl
    if not (math.isfinite(omega) and math.isfinite(u) and math.isfinite(theta) and math.isfinite(fh)):
        return TRIP_NON_FINITE, 0.0, run, sat
    if not armed:
        return TRIP_NONE, 0.0, run, sat
    a = abs(omega)
    if a > w_lim:
        return TRIP_OVERSPEED, a, run, sat
    x = theta_c * m_per_rev
    if abs(x) > x_lim and x * omega > 0.0:
        return TRIP_TRAVEL, abs(x), run, sat
    if abs(theta) >= stroke:
        return TRIP_END_STOP, abs(x), run, sat
    if follow_on:
        if abs(err) > e_lim:
            run += 1
            if run * dt > e_s:
                return TRIP_FOLLOWING, run * dt, run, sat
        else:
            run = 0
    if abs(u) >= i_max:
        sat += 1
    elif sat > 0:
        sat -= 1
    if sat * dt > sat_s:
        return TRIP_SATURATION, sat * dt, run, sat
    return TRIP_NONE, 0.0, run, sat


TRACK_START_MARGIN_M = 0.01
"""[m] kept free between the reference's excursion and the soft travel limit when Track starts:
room for the tracking error and for a trip's coast"""


def excursion_rev(reference) -> tuple[float, float] | None:
    """(lowest, highest) theta_d [rev] that ``reference`` (:mod:`stribeck.core.reference`) reaches from
    its start, where it moves the carriage from; None: no bound (a velocity held for ever)."""
    from stribeck.core.reference import Constant, Sine, Step, Table

    if isinstance(reference, Sine):  # theta_d = (a/f)(1 - cos f t): between 0 and 2a/f
        top = 2.0 * reference.amplitude_rps / reference.frequency_rad_s
        return min(0.0, top), max(0.0, top)
    if isinstance(reference, (Constant, Step)):
        return (0.0, 0.0) if reference.value_rps == 0.0 else None
    if isinstance(reference, Table):
        tab = reference.table
        if not reference.repeats and tab[0, -1] != 0.0:  # its last velocity is held
            return None
        return min(0.0, float(tab[2].min())), max(0.0, float(tab[2].max()))
    return None


def track_start_zone_m(reference, travel_limit_m: float, travel_m_per_rev: float) -> tuple[float, float] | None:
    """Where the carriage may be when Track starts ``reference`` [m], (lo, hi): from there the
    reference's excursion stays TRACK_START_MARGIN_M inside the soft travel limit
    ``travel_limit_m`` [m]. None: a reference without a bound (the travel trip guards it)."""
    ex = excursion_rev(reference)
    if ex is None:
        return None
    room = travel_limit_m - TRACK_START_MARGIN_M
    return -room - ex[0] * travel_m_per_rev, room - ex[1] * travel_m_per_rev
