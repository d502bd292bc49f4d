"""Training the friction network on identification data, with the baselines."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stribeck.core.errors import DataError
from stribeck.core.experiments.identify import IdentificationResult
from stribeck.core.network.baselines import BaselineResult, train_torch
from stribeck.core.network.lm import TrainingData, TrainResult, train_lm
from stribeck.core.network.model import heuristic_init, weights_to_json


@dataclass(frozen=True)
class Training:
    lm: TrainResult
    baselines: dict[str, BaselineResult]

    def to_json(self) -> dict:
        w = self.lm.weights
        return {
            "epochs": self.lm.epochs,
            "epochs_run": self.lm.epochs_run,
            "final_sse": self.lm.final_sse,
            "stop_reason": self.lm.stop_reason,
            "wall_s": self.lm.wall_s,
            "sse_per_epoch": self.lm.sse_per_epoch,
            **weights_to_json(w),
            "baselines": {k: b.to_json() for k, b in self.baselines.items()},
        }


def train(
    identification: IdentificationResult | TrainingData | None,
    *,
    baselines: bool = True,
    progress: bool = False,
    baseline_max_epochs: int = 5000,
    on_epoch=None,
) -> Training:
    """Levenberg-Marquardt from the heuristic start; then LBFGS and Adam from the same start
    until they reach 1.01 x LM's final SSE (or give up after ``baseline_max_epochs``)."""
    if identification is None:
        raise DataError("no identification data: run identify first")
    data = identification.training_data() if isinstance(identification, IdentificationResult) else identification
    if not np.isfinite(data.current_A).all():
        raise DataError("identification data has non-finite currents (a stiction ramp never broke away?)")
    init = heuristic_init(data.omega_rps, data.current_A)
    lm = train_lm(data, init, progress=progress, on_epoch=on_epoch)
    base = {}
    if baselines:
        target = 1.01 * lm.final_sse
        for name in ("lbfgs", "adam"):
            base[name] = train_torch(name, data, init, target, baseline_max_epochs)
    return Training(lm, base)
