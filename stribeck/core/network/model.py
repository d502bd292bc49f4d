"""The dedicated friction network of Fig. 2 (gray box).

Inputs omega_k and omega_{k-1} [rps]; three tanh hidden neurons without biases (Stribeck,
viscous, sign); one linear output, the friction estimate F_hat [A]:

    F_hat = sum_i W2[i] * tanh(W1[i, 0]*omega_k + W1[i, 1]*omega_{k-1})

The pruning ``mask`` fixes which W1 entries exist; masked entries are zero and stay zero.
Three equal views of it: :func:`f_hat` (compiled, for the loop), :func:`forward` /
:func:`jacobian` (numpy, for Levenberg-Marquardt) and :class:`FrictionNet` (torch, for the
baselines and the autograd checks). Tests check they agree.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from numba import njit

from stribeck.core.errors import DataError, ParameterError
from stribeck.core.params import PAPER_MASK, PAPER_W1, PAPER_W2, NetworkWeights


def make_weights(W1, W2, mask=None) -> NetworkWeights:
    """Validated :class:`NetworkWeights`: shapes 3x2 / 3 / 3x2, finite, mask of 0/1, masked W1 zero."""
    try:
        W1a = np.array(W1, dtype=float)
        W2a = np.array(W2, dtype=float)
        m = PAPER_MASK.copy() if mask is None else np.array(mask, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"network weights must be numbers: {exc}") from None
    if W1a.shape != (3, 2) or W2a.shape != (3,) or m.shape != (3, 2):
        raise ParameterError(f"network shapes must be W1 3x2, W2 3, mask 3x2; got {W1a.shape}, {W2a.shape}, {m.shape}")
    if not (np.isfinite(W1a).all() and np.isfinite(W2a).all()):
        raise ParameterError("network weights must be finite")
    if not np.isin(m, (0.0, 1.0)).all():
        raise ParameterError("mask entries must be 0 or 1")
    if np.any(np.abs(W1a) > 1e7) or np.any(np.abs(W2a) > 1e3):
        raise ParameterError("network weights out of range (|W1| <= 1e7 [1/rps], |W2| <= 1e3 [A])")
    return NetworkWeights(W1=W1a * m, W2=W2a, mask=m)


PAPER_WEIGHTS = make_weights(PAPER_W1, PAPER_W2)


def load_weights(path: str | Path) -> NetworkWeights:
    """Weights from a JSON file with ``W1`` (3x2), ``W2`` (3) and optionally ``mask``."""
    try:
        doc = json.loads(Path(path).read_text())
    except OSError as exc:
        raise DataError(f"cannot read weights file {path}: {exc.strerror}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DataError(f"weights file {path} is not valid JSON: {exc}") from None
    if not isinstance(doc, dict) or "W1" not in doc or "W2" not in doc:
        raise DataError(f"weights file {path} must be a JSON object with W1 and W2")
    try:
        return make_weights(doc["W1"], doc["W2"], doc.get("mask"))
    except ParameterError as exc:
        raise DataError(f"weights file {path}: {exc}") from None


def weights_to_json(w: NetworkWeights) -> dict:
    return {"W1": w.W1.tolist(), "W2": w.W2.tolist(), "mask": w.mask.tolist()}


# --- flat vector of the free weights (the masked W1 entries, row-major, then W2) -------------


def to_free(w: NetworkWeights) -> np.ndarray:
    return np.concatenate([w.W1[w.mask > 0], w.W2])


def from_free(p: np.ndarray, mask: np.ndarray) -> NetworkWeights:
    W1 = np.zeros((3, 2))
    n1 = int(mask.sum())
    W1[mask > 0] = p[:n1]
    return NetworkWeights(W1=W1, W2=np.array(p[n1:], dtype=float), mask=mask.copy())


def forward(w: NetworkWeights, omega_k: np.ndarray, omega_km1: np.ndarray) -> np.ndarray:
    """F_hat [A] for arrays of inputs [rps] (numpy)."""
    X = np.stack([omega_k, omega_km1])  # 2 x N
    return w.W2 @ np.tanh((w.W1 * w.mask) @ X)


def jacobian(w: NetworkWeights, omega_k: np.ndarray, omega_km1: np.ndarray) -> np.ndarray:
    """d F_hat / d (free weights), N x n_free, analytic."""
    X = np.stack([omega_k, omega_km1])
    H = np.tanh((w.W1 * w.mask) @ X)  # 3 x N
    cols = []
    rows, inputs = np.nonzero(w.mask > 0)
    for i, j in zip(rows, inputs, strict=True):
        cols.append(w.W2[i] * (1.0 - H[i] ** 2) * X[j])
    cols.extend(H)
    return np.stack(cols, axis=1)


@njit(cache=True)
def _tanh(z):
    # tanh(z) rounds to exactly +-1 in float64 beyond |z| = 19.1; skipping the call there
    # changes no bit and saves most of the sign neuron's cost (its gain is ~1e4 per rps).
    if z > 20.0:
        return 1.0
    if z < -20.0:
        return -1.0
    return math.tanh(z)


@njit(cache=True)
def f_hat(omega_k, omega_km1, W1, W2):
    """F_hat [A] for one sample (compiled). ``W1`` (3x2 array or nested tuple) must already
    be masked."""
    return (
        W2[0] * _tanh(W1[0][0] * omega_k + W1[0][1] * omega_km1)
        + W2[1] * _tanh(W1[1][0] * omega_k + W1[1][1] * omega_km1)
        + W2[2] * _tanh(W1[2][0] * omega_k + W1[2][1] * omega_km1)
    )


def heuristic_init(omega_rps: np.ndarray, current_A: np.ndarray, mask: np.ndarray = PAPER_MASK) -> NetworkWeights:
    """Start values before training, as the paper prescribes: input weights that give each
    neuron its role (sign neuron steep, ~1/band; Stribeck neuron ~1/(1 rps); viscous neuron
    in its quasi-linear range, 1e-4), then the output weights by linear least squares on the
    static pairs (the model is linear in W2 once W1 is fixed)."""
    W1 = np.array([1.0, 1e-4, 1e3])[:, None] * mask
    H = np.tanh(W1 @ np.stack([omega_rps, omega_rps]))
    W2, *_ = np.linalg.lstsq(H.T, current_A, rcond=None)
    return NetworkWeights(W1=W1, W2=W2, mask=mask.copy())


def _torch():
    import torch  # imported lazily: the loop and the CLI's fast paths never need it

    return torch


def torch_module(w: NetworkWeights):
    """A :class:`torch.nn.Module` (float64) holding ``w``; its forward takes N x 2 inputs [rps]."""
    torch = _torch()

    class FrictionNet(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.W1 = torch.nn.Parameter(torch.tensor(w.W1, dtype=torch.float64))
            self.W2 = torch.nn.Parameter(torch.tensor(w.W2, dtype=torch.float64))
            self.register_buffer("mask", torch.tensor(w.mask, dtype=torch.float64))

        def forward(self, x):
            return torch.tanh(x @ (self.W1 * self.mask).T) @ self.W2

        def weights(self) -> NetworkWeights:
            m = self.mask.detach().numpy()
            return NetworkWeights(W1=self.W1.detach().numpy() * m, W2=self.W2.detach().numpy().copy(), mask=m.copy())

    return FrictionNet()
