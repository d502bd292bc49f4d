"""A trace: named arrays with units, what every simulation returns and every consumer reads."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from stribeck.core.names import SIGNAL_UNITS


@dataclass(frozen=True)
class Trace:
    """Signals sampled on one time base ``t`` [s]; names and units from :mod:`stribeck.core.names`."""

    signals: dict[str, np.ndarray]
    meta: dict = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]

    def __len__(self) -> int:
        return len(self.signals["t"])

    @property
    def units(self) -> dict[str, str]:
        return {k: SIGNAL_UNITS.get(k, "") for k in self.signals}

    @staticmethod
    def concat(traces: list[Trace], meta: dict | None = None) -> Trace:
        keys = traces[0].signals.keys()
        return Trace({k: np.concatenate([tr.signals[k] for tr in traces]) for k in keys}, meta or {})

    def window(self, t0_s: float, t1_s: float) -> Trace:
        """Samples with t0 <= t < t1 [s]."""
        sel = (self["t"] >= t0_s) & (self["t"] < t1_s)
        return Trace({k: v[sel] for k, v in self.signals.items()}, dict(self.meta))
