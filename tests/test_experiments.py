import itertools

import numpy as np
import pytest

from stribeck.core.errors import DataError
from stribeck.core.experiments.identify import identify
from stribeck.core.experiments.train import train
from stribeck.core.network.model import forward
from stribeck.core.params import NOMINAL_FRICTION, NOMINAL_RIG

F_C = NOMINAL_FRICTION.F_C_A
REFERENCE = {("sim", "pid"): 4.87, ("sim", "nfl_paper"): 0.76, ("exp", "pid"): 6.24, ("exp", "nfl_paper"): 1.94}


def test_identification_136_pairs_inside_the_stroke(t1):
    ident = t1.identification
    assert ident.pairs == 136
    assert np.sum(ident.omega_rps > 0) == 68 and np.sum(ident.omega_rps < 0) == 68
    assert ident.max_abs_x_m < NOMINAL_RIG.stroke_m
    assert abs(ident.omega_rps).min() == pytest.approx(0.05, rel=1e-3)
    assert abs(ident.omega_rps).max() == pytest.approx(15.0, rel=1e-3)
    # on the nominal rig the settled holds sit on the friction curve
    assert np.max(np.abs(ident.current_A - NOMINAL_FRICTION.force_A(ident.omega_rps))) < 1e-6
    # breakaway within one ramp step (5e-6 A) above the static level, each direction
    assert ident.stiction_current_A[0] == pytest.approx(NOMINAL_FRICTION.F_S_A, abs=2e-5)
    assert ident.stiction_current_A[1] == pytest.approx(-NOMINAL_FRICTION.F_S_A, abs=2e-5)


@pytest.mark.parametrize(("gain_set", "run"), list(REFERENCE))
def test_reference_figures_with_paper_weights(t1, gain_set, run):
    assert t1.runs[gain_set][run].mean_rms_rps == pytest.approx(REFERENCE[gain_set, run], rel=0.10)


def test_trained_friction_curve_close_to_nominal(t1):
    w = np.concatenate([np.geomspace(0.05, 15, 500), -np.geomspace(0.05, 15, 500)])
    err = forward(t1.training.lm.weights, w, w) - NOMINAL_FRICTION.force_A(w)
    assert np.sqrt(np.mean(err**2)) < 0.03 * F_C


def test_trained_network_tracks_like_the_paper_weights(t1):
    for gs in ("sim", "exp"):
        assert t1.runs[gs]["nfl"].mean_rms_rps <= 1.2 * t1.runs[gs]["nfl_paper"].mean_rms_rps


def test_improvement_and_epochs(t1):
    doc = t1.to_json()
    assert doc["sim"]["improvement"] >= 0.726
    assert doc["sim"]["improvement"] == pytest.approx(1 - doc["sim"]["nfl_rms_rps"] / doc["sim"]["pid_rms_rps"])
    assert doc["training"]["epochs"] <= 236
    assert doc["identification"]["pairs"] == 136
    assert np.all(np.asarray(doc["training"]["W1"])[[0, 1, 2], [1, 1, 0]] == 0.0)


def test_train_without_identification_is_a_clear_error():
    with pytest.raises(DataError, match="identify"):
        train(None)


def test_baselines_run_on_the_same_data():
    tr = train(identify(), baseline_max_epochs=30)
    assert set(tr.baselines) == {"lbfgs", "adam"}
    for b in tr.baselines.values():
        assert b.epochs_run <= 30 and np.isfinite(b.final_sse)
        # LM's SSE is the target; in 30 epochs neither first-order method gets there
        assert b.final_sse > tr.lm.final_sse


def test_a_cycle_accumulator_that_keeps_the_latest_still_counts_every_cycle():
    """The live loop's accumulator (``keep``) holds only its latest cycles (at max speed it
    closes hundreds a second, for as long as the server runs); its count and mean still cover
    every cycle, equal to those of one that keeps them all."""
    from stribeck.core.experiments.cycles import CycleRms

    rng = np.random.default_rng(0)
    t = np.arange(200_000) * 1e-3  # 200 s of 1 s cycles, fed in blocks
    e = rng.normal(size=t.size) * (1 + t / 100)
    full, kept = CycleRms(1.0), CycleRms(1.0, keep=20)
    for a in range(0, t.size, 5000):
        full.add(t[a : a + 5000], e[a : a + 5000])
        kept.add(t[a : a + 5000], e[a : a + 5000])
    assert full.count == kept.count == 199 and len(full.values) == 199
    assert 20 <= len(kept.values) <= 40 and kept.values == full.values[-len(kept.values) :]
    assert kept.mean_rps == pytest.approx(float(np.mean(full.values)), rel=1e-12)
    assert CycleRms(1.0, keep=5).mean_rps is None


def test_a_cycle_accumulator_fed_in_blocks_of_any_size_scores_each_cycle_as_a_whole():
    """Blocks inside one cycle take a shortcut (the first and last sample's cycle); blocks of
    random sizes, most inside a cycle and some across one or more boundaries, give each
    cycle's RMS over its own samples and every boundary's position."""
    from stribeck.core.experiments.cycles import EDGE, CycleRms

    rng = np.random.default_rng(1)
    t = np.arange(30_000) * 1e-3
    e = rng.normal(size=t.size)
    acc, starts, a = CycleRms(0.7), [], 0
    while a < t.size:
        n = int(rng.choice([1, 7, 50, 300, 2000]))
        starts += [a + i for i in acc.add(t[a : a + n], e[a : a + n])]
        a += n
    idx = np.floor(t / 0.7 + EDGE).astype(int)
    bounds = [0, *np.flatnonzero(np.diff(idx)) + 1]
    assert starts == bounds
    want = [float(np.sqrt(np.mean(e[i:j] ** 2))) for i, j in itertools.pairwise(bounds)]
    assert acc.values == pytest.approx(want, rel=1e-12) and acc.count == len(want) == 42
