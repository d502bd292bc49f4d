import json

import numpy as np
import pytest
import torch

from stribeck.core.errors import DataError, ParameterError
from stribeck.core.experiments.identify import speeds
from stribeck.core.network.lm import TrainingData, train_lm
from stribeck.core.network.model import (
    PAPER_WEIGHTS,
    f_hat,
    forward,
    from_free,
    jacobian,
    load_weights,
    make_weights,
    to_free,
    torch_module,
)
from stribeck.core.params import NOMINAL_FRICTION, NOMINAL_RIG

F_C = NOMINAL_FRICTION.F_C_A


def _inputs(seed=0, n=300):
    rng = np.random.default_rng(seed)
    w = rng.uniform(-15, 15, n)
    w[:50] = rng.uniform(-0.01, 0.01, 50)  # around the sign neuron's switch
    return w, w + rng.normal(0, 1e-3, n)


def test_loop_evaluation_equals_numpy_and_torch():
    wk, wk1 = _inputs()
    w = PAPER_WEIGHTS
    compiled = np.array([f_hat(a, b, w.W1, w.W2) for a, b in zip(wk, wk1, strict=True)])
    net = torch_module(w)
    with torch.no_grad():
        t = net(torch.tensor(np.stack([wk, wk1], axis=1))).numpy()
    assert np.allclose(compiled, forward(w, wk, wk1), rtol=1e-14, atol=1e-16)
    assert np.allclose(compiled, t, rtol=1e-14, atol=1e-16)


def test_lm_jacobian_against_torch_autograd():
    rng = np.random.default_rng(1)
    w = make_weights(PAPER_WEIGHTS.W1 * rng.uniform(0.5, 1.5, (3, 2)), PAPER_WEIGHTS.W2 * rng.uniform(0.5, 1.5, 3))
    wk, wk1 = _inputs(2)
    mask = w.mask
    X = torch.tensor(np.stack([wk, wk1]))
    m = torch.tensor(mask)
    n1 = int(mask.sum())
    idx = torch.tensor(np.flatnonzero(mask.ravel() > 0))

    def f(p):
        W1 = torch.zeros(6, dtype=torch.float64).index_put((idx,), p[:n1]).reshape(3, 2) * m
        return p[n1:] @ torch.tanh(W1 @ X)

    J_torch = torch.func.jacrev(f)(torch.tensor(to_free(w))).numpy()
    assert np.allclose(jacobian(w, wk, wk1), J_torch, rtol=1e-12, atol=1e-14)


def _known_pairs(weights):
    w = np.concatenate([speeds(), -speeds()])
    band = NOMINAL_RIG.karnopp_band_rps
    w = np.concatenate([w, [band, -band]])
    return TrainingData(w, forward(weights, w, w))


def test_lm_recovers_a_known_network_and_its_identifiable_weights():
    truth = PAPER_WEIGHTS
    res = train_lm(_known_pairs(truth), max_epochs=1000)
    w = res.weights
    grid = np.concatenate([np.linspace(0.05, 15, 400), -np.linspace(0.05, 15, 400)])
    assert np.max(np.abs(forward(w, grid, grid) - forward(truth, grid, grid))) < 1e-3 * F_C
    # identifiable: Stribeck neuron (both weights), the sign neuron's output level and the
    # viscous slope W2*W1 (its tanh is linear there, so the two are not separately defined)
    assert w.W1[0, 0] == pytest.approx(truth.W1[0, 0], rel=1e-2)
    assert w.W2[0] == pytest.approx(truth.W2[0], rel=1e-2)
    assert w.W2[2] == pytest.approx(truth.W2[2], rel=1e-3)
    assert w.W1[1, 0] * w.W2[1] == pytest.approx(truth.W1[1, 0] * truth.W2[1], rel=1e-3)
    assert np.tanh(w.W1[2, 1] * NOMINAL_RIG.karnopp_band_rps) > 0.99  # the sign neuron saturates at the band
    assert np.all(w.W1[truth.mask == 0] == 0.0)  # pruned weights stay exactly zero
    assert res.sse_per_epoch == sorted(res.sse_per_epoch, reverse=True)  # LM never accepts an uphill step


def test_free_vector_round_trip():
    p = to_free(PAPER_WEIGHTS)
    assert p.tolist() == [3.12, 0.0006, 11308.0, -0.018, 2.05, 0.11]
    back = from_free(p, PAPER_WEIGHTS.mask)
    assert np.array_equal(back.W1, PAPER_WEIGHTS.W1) and np.array_equal(back.W2, PAPER_WEIGHTS.W2)


def test_training_without_data_is_a_clear_error():
    with pytest.raises(DataError, match="identification"):
        TrainingData(np.array([]), np.array([]))


@pytest.mark.parametrize(
    "content",
    [
        "not json",
        "[1, 2]",
        json.dumps({"W1": [[1, 2]], "W2": [1, 2, 3]}),
        json.dumps({"W1": [[1, 0], [1, 0], [0, 1]], "W2": [1, "x", 3]}),
        json.dumps({"W1": [[1, 0], [1, 0], [0, 1]], "W2": [1, 2]}),
    ],
)
def test_malformed_weights_file(tmp_path, content):
    p = tmp_path / "w.json"
    p.write_text(content)
    with pytest.raises(DataError):
        load_weights(p)


def test_weights_must_be_finite_and_masked_entries_are_zeroed(tmp_path):
    with pytest.raises(ParameterError):
        make_weights([[np.nan, 0], [0, 0], [0, 1]], [1, 2, 3])
    w = make_weights([[1, 5], [1, 5], [5, 1]], [1, 2, 3])
    assert np.array_equal(w.W1, [[1, 0], [1, 0], [0, 1]])
    p = tmp_path / "w.json"
    p.write_text(json.dumps({"W1": PAPER_WEIGHTS.W1.tolist(), "W2": PAPER_WEIGHTS.W2.tolist()}))
    assert np.array_equal(load_weights(p).W1, PAPER_WEIGHTS.W1)
