"""The tracking tasks beyond the paper's sine: references with the stated amplitude, frequency and
reversals; the payload step changes the stand-in at cycle 10."""

import math

import numpy as np
import pytest

from stribeck.core.errors import ParameterError
from stribeck.core.experiments.tasks import TASKS, make_task, plant_changes, with_payload
from stribeck.core.experiments.track import track
from stribeck.core.reference import Table
from stribeck.core.standin import Standin, make_effect


def _cycle(task, cycles=1, n=20001):
    t = np.linspace(0.0, cycles * task.period_s, n, endpoint=False)
    return t, *task.reference.sample(t)


def _reversals(w):
    s = np.sign(w[np.abs(w) > 1e-9])
    return int(np.count_nonzero(np.diff(s)))


@pytest.mark.parametrize(
    ("name", "amplitude", "period"), [("paper", 12.0, 2 * math.pi / 2.5), ("low-velocity", 0.2, 2 * math.pi / 0.5)]
)
def test_sine_tasks_have_their_amplitude_and_frequency(name, amplitude, period):
    task = make_task(name)
    assert task.period_s == pytest.approx(period)
    t, w, _, _ = _cycle(task)
    assert np.abs(w).max() == pytest.approx(amplitude, rel=1e-6)
    assert w[np.argmin(np.abs(t - period / 4))] == pytest.approx(amplitude, rel=1e-6)  # a sine, not a cosine
    assert _reversals(w) == 1  # the one inside the cycle; the other is at its boundary


def test_reversals_task_reverses_ten_times_a_cycle_and_repeats():
    task = make_task("reversals", cycles=3)
    assert isinstance(task.reference, Table) and task.period_s == pytest.approx(2 * math.pi / 2.5)
    t, w, _, th = _cycle(task, cycles=3, n=3 * 20000)
    assert _reversals(w) == 3 * 10 - 1  # 10 a cycle, counting the one at each cycle's start
    n = t.size // 3
    np.testing.assert_allclose(w[n : 2 * n], w[:n], atol=0.02)  # periodic (to the table's step: 115 rps/s * 1e-4 s)
    assert np.abs(w).max() < 14.5 and np.abs(th).max() < 7.0  # inside the overspeed trip and the stroke
    dt = task.reference.dt_s
    tab = task.reference.table
    np.testing.assert_allclose(np.diff(tab[2]) / dt, 0.5 * (tab[0, 1:] + tab[0, :-1]), atol=1e-3)  # theta = int omega
    np.testing.assert_allclose(np.diff(tab[0]) / dt, 0.5 * (tab[1, 1:] + tab[1, :-1]), rtol=1e-5, atol=1e-3)


def test_bad_task_and_bad_period_are_refused():
    with pytest.raises(ParameterError, match=r"unknown task 'fast'; choose one of paper, low-velocity, reversals"):
        make_task("fast")
    with pytest.raises(ParameterError, match="period_s"):
        Table(np.zeros((3, 2)), 1e-4, period_s=-1.0)
    assert set(TASKS) == {"paper", "low-velocity", "reversals", "payload-step"}


def test_payload_step_doubles_the_mass_from_cycle_10():
    sd = Standin.unit((make_effect("cogging"),), spread=None, noise=False)
    task = make_task("payload-step")
    ((cycle, heavier),) = plant_changes(task, sd)
    assert cycle == 10 and heavier.effect("payload").mass_factor == 2.0 and heavier.effect("cogging") is not None
    assert with_payload(with_payload(sd, 3.0), 2.0).effect("payload").mass_factor == 6.0
    with pytest.raises(ParameterError, match="stand-in"):
        plant_changes(task, None)
    kw = dict(cycles=11, reference=task.reference, standin=sd)
    same = track("nfl", **kw)
    stepped = track("nfl", changes=plant_changes(task, sd), **kw)
    k10 = round(10 * task.period_s / 1e-4)
    np.testing.assert_array_equal(stepped.trace["omega"][:k10], same.trace["omega"][:k10])  # bit for bit before
    assert not np.array_equal(stepped.trace["omega"][k10 + 1 : k10 + 200], same.trace["omega"][k10 + 1 : k10 + 200])
    np.testing.assert_array_equal(stepped.cycle_rms_rps[:10], same.cycle_rms_rps[:10])
    assert stepped.cycle_rms_rps[10] != same.cycle_rms_rps[10]
