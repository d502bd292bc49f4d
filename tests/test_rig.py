import json
import os
import subprocess
import sys

import numpy as np
import pytest

from stribeck.core.friction import CoulombViscous
from stribeck.core.loop import ClosedLoop, LoopConfig
from stribeck.core.params import GAIN_SETS, NOMINAL_FRICTION, NOMINAL_RIG
from stribeck.core.rig import plant_vector, rig_step

PLANT = plant_vector(NOMINAL_RIG)
FP = NOMINAL_FRICTION.kernel_params()
JP = NOMINAL_RIG.J_prime_A_per_rps2


def test_j_prime_matches_datasheet():
    assert pytest.approx(5.03e-5, rel=1e-3) == JP
    assert NOMINAL_RIG.travel_m_per_rev == pytest.approx(6.283e-3, rel=1e-4)
    assert NOMINAL_RIG.stroke_rev == pytest.approx(23.87, rel=1e-3)


@pytest.mark.parametrize("u", [0.0, 0.05, -0.1, 0.110, -0.110])
def test_current_at_or_below_static_level_keeps_carriage_at_rest(u):
    theta, omega = 1.0, 0.0
    for _ in range(1000):
        theta, omega, fr = rig_step(theta, omega, u, FP, PLANT)
    assert omega == 0.0 and theta == 1.0
    assert fr == u  # static friction balances the current exactly


@pytest.mark.parametrize("u", [0.111, -0.12, 0.5])
def test_current_above_static_level_breaks_away(u):
    _, omega, fr = rig_step(0.0, 0.0, u, FP, PLANT)
    assert np.sign(omega) == np.sign(u)
    assert omega == pytest.approx(NOMINAL_RIG.dt_s * (u - np.sign(u) * 0.110) / JP)
    assert fr == np.sign(u) * 0.110


def test_velocity_inside_band_is_held_at_zero_when_sticking():
    # a small velocity inside the band with a sub-breakaway current stops dead, not drifts
    _, omega, _ = rig_step(0.0, 0.9e-3, 0.05, FP, PLANT)
    assert omega == 0.0


def test_semi_implicit_euler_against_exact_solution():
    """Open loop, viscous friction only: J' dw/dt = u - Fv w has an exact solution."""
    fv, u = 0.002, 0.05
    rig_fr = CoulombViscous(0.0, 0.0, fv, fv)
    loop = ClosedLoop(LoopConfig(controller="open_loop", friction=rig_fr))
    tr = loop.run(2000, u)  # 0.2 s, about 8 time constants
    t = tr["t"]
    exact = (u / fv) * (1 - np.exp(-fv * t / JP))
    assert np.max(np.abs(tr["omega"] - exact)) < 0.01 * u / fv  # Euler error is O(dt/tau)
    # semi-implicit: the angle integrates the new velocity
    assert tr["theta"][1] == pytest.approx(NOMINAL_RIG.dt_s * tr["omega"][1])


def test_end_stops_hold_the_carriage():
    loop = ClosedLoop(LoopConfig(controller="open_loop"))
    tr = loop.run(50_000, 0.5)  # pushes hard into the + stop
    assert tr["x"].max() == pytest.approx(NOMINAL_RIG.stroke_m)
    assert tr["omega"][-1] == 0.0
    tr = loop.run(50_000, -0.5)
    assert tr["x"].min() == pytest.approx(-NOMINAL_RIG.stroke_m)


def _nfl():
    return ClosedLoop(LoopConfig(controller="nfl", gains=GAIN_SETS["sim"]["nfl"]))


def test_same_inputs_same_trajectory_bit_for_bit():
    a, b = _nfl().run(30_000), _nfl().run(30_000)
    for k in a.signals:
        assert np.array_equal(a[k], b[k]), k


def test_trajectory_does_not_depend_on_block_size():
    whole = _nfl().run(30_000)
    loop, parts = _nfl(), []
    rng = np.random.default_rng(0)
    while sum(len(p) for p in parts) < 30_000:
        parts.append(loop.run(int(min(rng.integers(1, 2500), 30_000 - sum(len(p) for p in parts)))))
    for k in ("omega", "theta", "u", "friction_hat", "omega_ref"):
        assert np.array_equal(whole[k], np.concatenate([p[k] for p in parts])), k


def test_sine_phasor_matches_exact_reference():
    tr = _nfl().run(25_000)
    w, _, th = LoopConfig().reference.sample(tr["t"])
    assert np.max(np.abs(tr["omega_ref"] - w)) < 1e-11
    assert np.max(np.abs(tr["theta_ref"] - th)) < 1e-11


def test_compiled_loop_equals_interpreted_loop():
    """The same loop with numba's JIT off (plain Python) gives the same bits."""
    code = (
        "import json; from tests.test_rig import _nfl; tr = _nfl().run(3000); "
        "print(json.dumps({k: tr[k].tolist() for k in ('omega', 'theta', 'u')}))"
    )
    env = dict(os.environ, NUMBA_DISABLE_JIT="1", PYTHONPATH=os.getcwd())
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    py = json.loads(out.stdout)
    tr = _nfl().run(3000)
    for k in py:
        assert np.array_equal(np.array(py[k]), tr[k]), k
