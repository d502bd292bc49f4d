"""The loop thread's parts on their own: every command the loop takes has a handler, the trips
the guard catches read as before (reason, detail, time), and the guard is armed as the modes
need; the checks are one definition that the guard and the scan share."""

import typing
from types import SimpleNamespace

import numpy as np
import pytest

from stribeck.core.params import NOMINAL_RIG, TRIP_LIMITS
from stribeck.core.trips import (
    G_ARMED,
    G_CODE,
    G_FOLLOW,
    G_K,
    G_ON,
    G_RUN,
    G_VALUE,
    N_GUARD,
    NON_FINITE_DETAIL,
    TRIP_END_STOP,
    TRIP_FOLLOWING,
    TRIP_NON_FINITE,
    TRIP_OVERSPEED,
    TRIP_SATURATION,
    TRIP_TRAVEL,
    Trip,
    caught_trip,
    guard_limits,
    guard_sample,
    guard_settings,
    scan_block,
)
from stribeck.server import commands as cm
from stribeck.server.loop.dispatch import HANDLERS, apply_params, handler_for, set_mode
from stribeck.server.loop.pacer import BLOCK_MAX_SPEED_S, BLOCK_S, block_steps

DT = NOMINAL_RIG.dt_s
LIM = TRIP_LIMITS


def test_every_command_of_the_union_has_a_handler():
    models = typing.get_args(typing.get_args(cm.Command)[0])
    for model in models:
        if model is cm.LoadParamsetOp:  # the API turns it into a ParamsPatch of the saved set
            with pytest.raises(cm.CommandError, match="unknown command"):
                handler_for(model.model_construct())
            continue
        assert handler_for(model.model_construct()) in HANDLERS.values(), model
    assert handler_for(cm.ParamsOp.model_construct()) is apply_params  # a ParamsPatch's
    assert handler_for(cm.ModeRequest.model_construct()) is set_mode
    assert handler_for(cm.ServingOp()) is HANDLERS[cm.ServingOp]


def guard_with(code: int, k: int, value: float) -> np.ndarray:
    g = np.zeros(N_GUARD)
    g[G_CODE], g[G_K], g[G_VALUE] = code, k, value
    return g


@pytest.mark.parametrize(
    ("code", "value", "reason", "detail"),
    [
        (TRIP_OVERSPEED, 30.4031, "overspeed", f"|omega| 30.403 rps > {LIM.overspeed_rps} rps"),
        (
            TRIP_TRAVEL,
            0.14123,
            "travel_limit",
            f"|x| 0.1412 m beyond the soft limit {LIM.travel_limit_m} m, moving outward",
        ),
        (TRIP_END_STOP, 0.15, "travel_limit", "end stop contact at |x| 0.1500 m"),
        (
            TRIP_FOLLOWING,
            0.5012,
            "following_error",
            f"|omega_ref - omega| > {LIM.following_error_rps} rps for 0.50 s",
        ),
        (TRIP_SATURATION, 2.0, "saturation", f"current at the {NOMINAL_RIG.i_max_A} A clamp for a net 2.00 s"),
    ],
)
def test_a_caught_trip_reads_its_reason_detail_and_sample(code, value, reason, detail):
    trip = caught_trip(guard_with(code, 1234, value), DT, LIM, NOMINAL_RIG.i_max_A)
    assert trip == Trip(reason, detail, 1234 * DT)


def test_non_finite_trips_at_its_sample_or_now():
    at_sample = Trip("non_finite", NON_FINITE_DETAIL, 7 * DT)
    assert caught_trip(guard_with(TRIP_NON_FINITE, 7, 0.0), DT, LIM, 1.0) == at_sample
    # a state the guard did not catch (no code) trips now: no sample to point at
    assert caught_trip(guard_with(0, 7, 0.0), DT, LIM, 1.0, state_finite=False) == Trip(
        "non_finite", NON_FINITE_DETAIL, None
    )
    assert caught_trip(guard_with(0, 7, 0.0), DT, LIM, 1.0) is None


def test_the_guard_settings_arm_what_the_mode_needs():
    g = np.zeros(N_GUARD)
    g[G_ON:G_RUN] = guard_settings(LIM, NOMINAL_RIG, driving=False, follow=False)
    assert (g[G_ON], g[G_ARMED], g[G_FOLLOW]) == (1.0, 0.0, 0.0)
    g[G_ON:G_RUN] = guard_settings(LIM, NOMINAL_RIG, driving=True, follow=True)
    assert (g[G_ON], g[G_ARMED], g[G_FOLLOW]) == (1.0, 1.0, 1.0)
    assert guard_limits(g)[3:] == (
        LIM.overspeed_rps,
        LIM.travel_limit_m,
        NOMINAL_RIG.travel_m_per_rev,
        NOMINAL_RIG.stroke_rev,
        LIM.following_error_rps,
        LIM.following_error_s,
        NOMINAL_RIG.i_max_A,
        LIM.saturation_s,
    )


def first_trip(seed: int, lim) -> tuple[int, dict]:
    """A random run fed to the guard one sample at a time, until it trips: its code, and what the
    scan of the samples so far says of each limit at that sample (or of the whole run)."""
    rng = np.random.default_rng(seed)
    n = 300
    i_max = NOMINAL_RIG.i_max_A
    w = np.cumsum(rng.normal(0, rng.uniform(0.01, 3.0), n))
    u = np.clip(rng.normal(rng.uniform(-2, 2) * i_max, rng.uniform(0.1, 1.0) * i_max, n), -i_max, i_max)
    theta = np.cumsum(w) * DT * rng.uniform(1, 400)
    err = rng.normal(rng.uniform(-5, 5), rng.uniform(0.1, 3), n)
    fh = rng.normal(0, 0.1, n)
    x = theta * NOMINAL_RIG.travel_m_per_rev
    g = np.zeros(N_GUARD)
    g[G_ON:G_RUN] = guard_settings(lim, NOMINAL_RIG, driving=True, follow=True)
    gl = guard_limits(g)
    run = sat = 0
    for k in range(n):
        code, _, run, sat = guard_sample(gl, True, run, sat, theta[k], w[k], theta[k], u[k], fh[k], err[k], DT)
        finite, w_max, outward, end_stop, longest, run_s, peak, sat_s = scan_block(
            w[: k + 1], u[: k + 1], theta[: k + 1], x[: k + 1], fh[: k + 1], err[: k + 1],
            lim.travel_limit_m, NOMINAL_RIG.stroke_rev, lim.following_error_rps, NOMINAL_RIG.i_max_A, 0, 0,
        )  # fmt: skip
        seen = {
            TRIP_OVERSPEED: w_max > lim.overspeed_rps,
            TRIP_TRAVEL: outward,
            TRIP_END_STOP: end_stop,
            TRIP_FOLLOWING: longest * DT > lim.following_error_s,
            TRIP_SATURATION: peak * DT > lim.saturation_s,
        }
        if code != 0:
            return code, seen
        assert finite and not any(seen.values()), (seed, k)
        assert (run, sat) == (run_s, sat_s), (seed, k)
    return 0, seen


def test_the_guard_and_the_scan_agree_sample_by_sample():
    """The guard trips at the first sample where the scan of the samples so far sees a limit
    crossed, and it is one of the limits the scan sees: one definition of each check."""
    lim = SimpleNamespace(
        overspeed_rps=20.0, travel_limit_m=0.05, following_error_rps=3.0, following_error_s=0.001, saturation_s=0.002
    )
    codes = set()
    for seed in range(60):
        code, seen = first_trip(seed, lim)
        assert code == 0 or seen[code], (seed, code)
        codes.add(code)
    assert len(codes - {0}) >= 4, codes  # the runs reach most of the checks


def test_a_block_is_5_ms_of_wall_time_paced_and_1_s_flat_out():
    assert block_steps(1.0, DT) == round(BLOCK_S / DT)
    assert block_steps(10.0, DT) == 10 * round(BLOCK_S / DT)
    assert block_steps(None, DT) == round(BLOCK_MAX_SPEED_S / DT)
