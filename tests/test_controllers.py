import math
from dataclasses import replace

import numpy as np
import pytest

from stribeck.core.control import NFLGains, PIDGains, PIGains
from stribeck.core.control.clamp import clamp
from stribeck.core.control.nfl import nfl_step
from stribeck.core.control.open_loop import open_loop_step
from stribeck.core.control.pi import pi_step
from stribeck.core.control.pid import pid_step
from stribeck.core.errors import ParameterError
from stribeck.core.experiments.track import track
from stribeck.core.params import NOMINAL_RIG


def test_pid_hand_checked():
    u, integ, filt = pid_step(2.0, 0.1, 0.004, 0.01, 0.07, 0.005, 100.0, 1.5, 1e-4)
    # D = N (kd e - f) = 100 (0.01 - 0.004) = 0.6;  u = kp e + I + D = 0.02 + 0.1 + 0.6
    assert u == pytest.approx(0.72)
    assert integ == pytest.approx(0.1 + 1e-4 * 0.07 * 2.0)
    assert filt == pytest.approx(0.004 + 1e-4 * 0.6)


def test_pid_filtered_derivative_matches_continuous_filter():
    """Step in e: D(s) = kd s/(1 + s/N) answers kd N exp(-N t)."""
    kd, n, dt = 0.005, 100.0, 1e-4
    filt, ds = 0.0, []
    for _ in range(500):
        u, _, filt = pid_step(1.0, 0.0, filt, 0.0, 0.0, kd, n, 1e9, dt)
        ds.append(u)
    t = np.arange(500) * dt
    # forward Euler: relative error about k (N dt)^2 / 2, 1.25 % after 2.5 time constants
    assert np.allclose(ds, kd * n * np.exp(-n * t), rtol=0.03, atol=1e-5)


def test_pi_hand_checked():
    u, integ = pi_step(0.5, 0.02, 0.2, 10.0, 1.5, 1e-4)
    assert u == pytest.approx(0.12)
    assert integ == pytest.approx(0.02 + 1e-4 * 10.0 * 0.5)


def test_nfl_hand_checked():
    u = nfl_step(1.0, 0.01, 30.0, 0.1, 1000.0, 500.0, 5e-5, 1.5)
    assert u == pytest.approx(5e-5 * (30.0 + 500.0 + 10.0) + 0.1)


def test_clamp_everywhere():
    assert clamp(2.0, 1.5) == 1.5 and clamp(-9.0, 1.5) == -1.5 and clamp(0.3, 1.5) == 0.3
    assert open_loop_step(3.0, 1.5) == 1.5
    assert nfl_step(100.0, 10.0, 0.0, 0.0, 1000.0, 500.0, 5e-5, 1.5) == 1.5


def test_anti_windup_freezes_integral_only_while_pushing_into_the_clamp():
    u, integ, _ = pid_step(200.0, 0.5, 0.0, 0.01, 0.07, 0.0, 100.0, 1.5, 1e-4)
    assert u == 1.5 and integ == 0.5  # saturated, error pushes further: frozen
    u, integ = pi_step(1.0, -3.0, 0.01, 10.0, 1.5, 1e-4)
    assert u == -1.5 and integ > -3.0  # saturated the other way: the error unwinds it


def test_clamp_and_anti_windup_do_not_touch_table1_runs():
    wide = replace(NOMINAL_RIG, i_max_A=100.0)
    for c in ("pid", "nfl"):
        for gs in ("sim", "exp"):
            a = track(c, gain_set=gs, cycles=3)
            b = track(c, gain_set=gs, cycles=3, rig=wide)
            assert np.abs(a.trace["u"]).max() < NOMINAL_RIG.i_max_A
            assert np.array_equal(a.trace["omega"], b.trace["omega"])


@pytest.mark.parametrize(
    ("cls", "kw"),
    [
        (PIDGains, dict(kp=math.nan, ki=0.07, kd=0.005)),
        (PIDGains, dict(kp=0.01, ki=math.inf, kd=0.005)),
        (PIDGains, dict(kp=0.01, ki=0.07, kd=-1.0)),
        (PIGains, dict(kp=1e9, ki=1.0)),
        (NFLGains, dict(kp="600", kv=250.0)),
        (NFLGains, dict(kp=True, kv=250.0)),
    ],
)
def test_bad_gains_are_refused(cls, kw):
    with pytest.raises(ParameterError):
        cls(**kw)
