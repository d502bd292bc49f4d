"""Training baselines for comparison with Levenberg-Marquardt: torch's LBFGS and Adam on the
same data, the same start and the same torch module (float64, full batch)."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from stribeck.core.network.lm import TrainingData
from stribeck.core.network.model import torch_module
from stribeck.core.params import NetworkWeights


@dataclass(frozen=True)
class BaselineResult:
    name: str
    epochs: int | None
    """epochs until the SSE first reached the target; None if it never did"""
    epochs_run: int
    final_sse: float
    wall_s: float
    """wall time until the target was reached (or of the whole run) [s]"""

    def to_json(self) -> dict:
        return {
            "epochs": self.epochs,
            "epochs_run": self.epochs_run,
            "final_sse": self.final_sse,
            "wall_s": self.wall_s,
            "reached_target": self.epochs is not None,
        }


def train_torch(
    name: str, data: TrainingData, init: NetworkWeights, target_sse: float, max_epochs: int
) -> BaselineResult:
    """Full-batch training with ``name`` in {"lbfgs", "adam"} until SSE <= ``target_sse``."""
    import torch

    net = torch_module(init)
    X = torch.tensor(np.stack([data.omega_rps, data.omega_rps], axis=1))
    y = torch.tensor(data.current_A)
    if name == "lbfgs":
        # One epoch = one .step(), up to 20 full-batch iterations with a strong-Wolfe line
        # search (with max_iter=1 torch's line search does not move from this start).
        # tolerance_grad off: at the heuristic start W2 is least-squares optimal, the
        # gradient is tiny and the default would stop LBFGS before its first step.
        opt = torch.optim.LBFGS(
            net.parameters(),
            lr=1.0,
            max_iter=20,
            history_size=20,
            line_search_fn="strong_wolfe",
            tolerance_grad=0.0,
        )
    elif name == "adam":
        opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    else:
        raise ValueError(f"unknown baseline {name!r}")

    def closure():
        opt.zero_grad()
        loss = ((net(X) - y) ** 2).sum()
        loss.backward()
        return loss

    t0 = time.perf_counter()
    with torch.no_grad():
        sse = float(((net(X) - y) ** 2).sum())
    reached = 0 if sse <= target_sse else None
    epoch = 0
    while reached is None and epoch < max_epochs:
        opt.step(closure)
        epoch += 1
        with torch.no_grad():
            sse = float(((net(X) - y) ** 2).sum())
        if not np.isfinite(sse):
            break
        if sse <= target_sse:
            reached = epoch
    return BaselineResult(name, reached, epoch, sse, time.perf_counter() - t0)
