"""Levenberg-Marquardt training of the friction network, batch mode, with pruning.

Each epoch: Jacobian of all pairs at the current weights, then the damped Gauss-Newton step
(J'J + mu*diag(J'J)) dp = J'r over the free weights only (masked weights are not in the
vector, so they stay exactly zero). A step that lowers the SSE is taken and mu shrinks by
10; otherwise mu grows by 10 and the step is retried, within the same epoch. Marquardt's
diagonal scaling matters here: the input weights span 1e-4 (viscous) to 1e4 (sign).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from tqdm import tqdm

from stribeck.core.errors import DataError
from stribeck.core.network.model import forward, from_free, heuristic_init, jacobian, to_free
from stribeck.core.params import NetworkWeights


@dataclass(frozen=True)
class TrainingData:
    """Static velocity-current pairs, presented as omega_k = omega_{k-1} = omega."""

    omega_rps: np.ndarray
    current_A: np.ndarray

    def __post_init__(self) -> None:
        w, i = np.asarray(self.omega_rps), np.asarray(self.current_A)
        if w.ndim != 1 or w.shape != i.shape:
            raise DataError(f"training data must be two 1-D arrays of one length, got {w.shape} and {i.shape}")
        if w.size < 6:
            raise DataError(
                f"training needs identification data: {w.size} pairs given (>= 6 needed); run identify first"
            )
        if not (np.isfinite(w).all() and np.isfinite(i).all()):
            raise DataError("training data contains non-finite values")


@dataclass
class TrainResult:
    weights: NetworkWeights
    sse_per_epoch: list[float] = field(default_factory=list)
    """SSE [A^2] after each epoch; entry 0 is the initial SSE"""
    stop_reason: str = ""
    wall_s: float = 0.0

    @property
    def epochs_run(self) -> int:
        return len(self.sse_per_epoch) - 1

    @property
    def final_sse(self) -> float:
        return self.sse_per_epoch[-1]

    @property
    def epochs(self) -> int:
        """Epochs until the SSE is within 1 % of its final value."""
        target = 1.01 * self.final_sse
        return next(k for k, s in enumerate(self.sse_per_epoch) if s <= target)


def sse(w: NetworkWeights, data: TrainingData) -> float:
    r = data.current_A - forward(w, data.omega_rps, data.omega_rps)
    return float(r @ r)


def train_lm(
    data: TrainingData,
    init: NetworkWeights | None = None,
    *,
    max_epochs: int = 500,
    mu0: float = 1e-2,
    mu_max: float = 1e10,
    rel_tol: float = 1e-6,
    patience: int = 3,
    progress: bool = False,
    on_epoch=None,
) -> TrainResult:
    """Train on ``data`` from ``init`` (default: :func:`heuristic_init`).

    Stops when the SSE has fallen by less than ``rel_tol`` (relative) for ``patience``
    epochs in a row, when no step lowers it even at ``mu_max``, or at ``max_epochs``.
    ``on_epoch(epoch, sse)`` is called after each epoch (a progress display; it may raise to
    cancel the training).
    """
    t0 = time.perf_counter()
    w = init if init is not None else heuristic_init(data.omega_rps, data.current_A)
    mask = w.mask
    p = to_free(w)
    x = data.omega_rps
    r = data.current_A - forward(w, x, x)
    e = float(r @ r)
    res = TrainResult(weights=w, sse_per_epoch=[e])
    mu, calm = mu0, 0
    bar = tqdm(total=max_epochs, desc="LM", unit="epoch", disable=None if progress else True, leave=False)
    for _ in range(max_epochs):
        J = jacobian(from_free(p, mask), x, x)
        A, g = J.T @ J, J.T @ r
        D = np.diag(np.maximum(np.diag(A), 1e-30))
        while True:
            try:
                dp = np.linalg.solve(A + mu * D, g)
            except np.linalg.LinAlgError:
                dp = None
            if dp is not None:
                trial = from_free(p + dp, mask)
                r_new = data.current_A - forward(trial, x, x)
                e_new = float(r_new @ r_new)
                if np.isfinite(e_new) and e_new < e:
                    break
            mu *= 10.0
            if mu > mu_max:
                res.stop_reason = "no step lowers the SSE (mu at its limit)"
                break
        if res.stop_reason:
            break
        p, r, improvement = p + dp, r_new, (e - e_new) / e
        e, mu = e_new, max(mu / 10.0, 1e-12)
        res.sse_per_epoch.append(e)
        bar.update(1)
        bar.set_postfix(sse=f"{e:.3e}")
        if on_epoch is not None:
            on_epoch(len(res.sse_per_epoch) - 1, e)
        calm = calm + 1 if improvement < rel_tol else 0
        if calm >= patience:
            res.stop_reason = f"SSE change below {rel_tol:g} for {patience} epochs"
            break
    else:
        res.stop_reason = f"max_epochs={max_epochs} reached"
    bar.close()
    res.weights = from_free(p, mask)
    res.wall_s = time.perf_counter() - t0
    return res
