"""The protective trips, compiled, in two forms:

- the guard (:func:`guard_sample`), inside the block step of both kernels (:func:`stribeck.core.loop.run_block`,
  :func:`stribeck.core.standin.kernel.standin_block`): each sample is checked as it is stepped, so a trip
  acts at the sample that crosses a limit, not at the end of its block (at max speed a block
  is 1 s: an open-loop run tripped at 129 rps for a 30 rps limit);
- :func:`scan_block`, one pass over a finished run's samples for every check (the sweeps and
  comparisons that score whole runs offline).

Both check non-finite numbers, overspeed, travel beyond the soft limit moving outward, end stop
contact, following error and net time at the current clamp, each check defined once
(:func:`all_finite`, :func:`moving_outward`, :func:`at_end_stop`, :func:`following_run`,
:func:`clamp_count`) and inlined into both.

The loop's owner arms the guard with :func:`guard_settings` and reads what it caught with
:func:`caught_trip`, pure functions of the limits, the rig and the guard's vector.
:func:`track_start_zone_m` says where Track may start a reference without it running the
carriage past the soft limit."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit


# The checks themselves, one definition each: the guard and the scan both inline them.
@njit(cache=True, inline="always")
def all_finite(omega, u, theta, fh) -> bool:
    """velocity ``omega`` [rps], command ``u`` [A], angle ``theta`` [rev] and F_hat ``fh`` [A] are all finite"""
    return math.isfinite(omega) and math.isfinite(u) and math.isfinite(theta) and math.isfinite(fh)


@njit(cache=True, inline="always")
def moving_outward(x_m, omega, travel_limit_m) -> bool:
    """the carriage at ``x_m`` [m] is beyond the soft travel limit [m] and ``omega`` [rps] takes it further out"""
    return abs(x_m) > travel_limit_m and x_m * omega > 0.0


@njit(cache=True, inline="always")
def at_end_stop(theta, stroke_rev) -> bool:
    """the angle ``theta`` [rev] touches an end stop of the stroke [rev]"""
    return abs(theta) >= stroke_rev


@njit(cache=True, inline="always")
def following_run(run, err, follow_rps):
    """The run of samples with |error| > ``follow_rps`` [rps] after this sample's ``err`` [rps]:
    one longer, or none."""
    return run + 1 if abs(err) > follow_rps else 0


@njit(cache=True, inline="always")
def clamp_count(sat, u, i_max_A):
    """The net count of samples at the current clamp after this sample's ``u`` [A]: up one at
    |u| >= ``i_max_A``, down one off it, floored at 0."""
    if abs(u) >= i_max_A:
        return sat + 1
    return sat - 1 if sat > 0 else sat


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
        wk = w[k]
        if not all_finite(wk, u[k], theta[k], fhat[k]):
            finite = False
        a = abs(wk)
        if a > w_max:
            w_max = a
        if moving_outward(x[k], wk, travel_limit_m):
            outward = True
        if at_end_stop(theta[k], stroke_rev):
            end_stop = True
        run = following_run(run, err[k], follow_rps)
        if run > longest:
            longest = run
        s = clamp_count(s, u[k], i_max_A)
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
    if not all_finite(omega, u, theta, fh):
        return TRIP_NON_FINITE, 0.0, run, sat
    if not armed:
        return TRIP_NONE, 0.0, run, sat
    a = abs(omega)
    if a > w_lim:
        return TRIP_OVERSPEED, a, run, sat
    x = theta_c * m_per_rev
    if moving_outward(x, omega, x_lim):
        return TRIP_TRAVEL, abs(x), run, sat
    if at_end_stop(theta, stroke):
        return TRIP_END_STOP, abs(x), run, sat
    if follow_on:
        run = following_run(run, err, e_lim)
        if run * dt > e_s:
            return TRIP_FOLLOWING, run * dt, run, sat
    sat = clamp_count(sat, u, i_max)
    if sat * dt > sat_s:
        return TRIP_SATURATION, sat * dt, run, sat
    return TRIP_NONE, 0.0, run, sat


NON_FINITE_DETAIL = "a non-finite number in the rig or the controller"


@dataclass(frozen=True, slots=True)
class Trip:
    """A trip the guard caught (or a non-finite state it could not see)."""

    reason: str
    """one of TRIP_REASONS' values"""
    detail: str
    """what crossed which limit, with the value at the sample that crossed it"""
    at_s: float | None
    """the time of that sample [s]; None: now (a non-finite state after the block)"""


def guard_settings(limits, rig, driving: bool, follow: bool) -> tuple[float, ...]:
    """The values of ``guard[G_ON:G_RUN]``: the non-finite check always, the motion trips while
    ``driving`` (something moves the rig), the following error with ``follow`` (no activity
    drives it; the kernel leaves it out in open loop). ``limits``: a
    :class:`stribeck.core.params.TripLimits`; ``rig``: the rig's parameters."""
    return (
        1.0,
        float(driving),
        float(follow),
        limits.overspeed_rps,
        limits.travel_limit_m,
        rig.travel_m_per_rev,
        rig.stroke_rev,
        limits.following_error_rps,
        limits.following_error_s,
        rig.i_max_A,
        limits.saturation_s,
    )


def trip_detail(code: int, value: float, limits, i_max_A: float) -> str:
    """What crossed which limit, with ``value`` (the guard's) at the sample that crossed it."""
    if code == TRIP_OVERSPEED:
        return f"|omega| {value:.3f} rps > {limits.overspeed_rps} rps"
    if code == TRIP_TRAVEL:
        return f"|x| {value:.4f} m beyond the soft limit {limits.travel_limit_m} m, moving outward"
    if code == TRIP_END_STOP:
        return f"end stop contact at |x| {value:.4f} m"
    if code == TRIP_FOLLOWING:
        return f"|omega_ref - omega| > {limits.following_error_rps} rps for {value:.2f} s"
    return f"current at the {i_max_A} A clamp for a net {value:.2f} s"


def caught_trip(guard: np.ndarray, dt_s: float, limits, i_max_A: float, state_finite: bool = True) -> Trip | None:
    """The trip in ``guard`` after a block (None: none), its sample's time from the step ``dt_s``
    [s]. ``state_finite``: the rig's and the controller's state after the block are finite (a
    non-finite one trips now, even where no sample caught it)."""
    code = int(guard[G_CODE])
    at_s = float(guard[G_K]) * dt_s
    if code == TRIP_NON_FINITE or not state_finite:
        return Trip(TRIP_REASONS[TRIP_NON_FINITE], NON_FINITE_DETAIL, at_s if code == TRIP_NON_FINITE else None)
    if code == TRIP_NONE:
        return None
    return Trip(TRIP_REASONS[code], trip_detail(code, float(guard[G_VALUE]), limits, i_max_A), at_s)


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
