"""The running Track's figures: the RMS of the velocity error over each cycle of its reference,
kept by the loop thread block by block for the state and the captures' cycle trigger."""

from __future__ import annotations

from stribeck.core.experiments.cycles import CycleRms
from stribeck.core.reference import PAPER_REFERENCE
from stribeck.core.trace import Trace

CYCLE_HISTORY = 200
"""cycles of RMS error the state lists (the latest)"""


class TrackCycles:
    def __init__(self) -> None:
        self.rms: CycleRms | None = None
        """the cycles since Track (or its reference) started; None: none yet"""
        self._history_key: tuple | None = None
        self._history: list[float] = []

    def restart(self) -> None:
        """A new Track, or a new reference: counted afresh from the next block."""
        self.rms = None

    def add(self, tr: Trace, t0_s: float, reference) -> list[int]:
        """Block ``tr`` of a Track whose ``reference`` started at ``t0_s`` [s]; returns the
        indices in ``tr`` where a cycle starts."""
        if self.rms is None:
            # a reference without a period (constant, step) is scored over the paper's cycle
            self.rms = CycleRms(getattr(reference, "period_s", PAPER_REFERENCE.period_s), keep=CYCLE_HISTORY)
        return self.rms.add(tr["t"] - t0_s, tr["error"])

    @property
    def values(self) -> list[float]:
        """RMS error of the latest closed cycles [rps] (CYCLE_HISTORY or more of them)."""
        return self.rms.values if self.rms is not None else []

    @property
    def count(self) -> int:
        """cycles closed since Track started"""
        return self.rms.count if self.rms is not None else 0

    @property
    def mean_rps(self) -> float | None:
        """the mean of every closed cycle's RMS [rps] (None: no Track yet)"""
        return self.rms.mean_rps if self.rms is not None else None

    def history(self) -> list[float]:
        """The newest CYCLE_HISTORY cycles' RMS [rps]: the same list until a cycle closes (the
        loop's process sends it only when it is not the one it sent before)."""
        key = (self.rms, self.count)
        if key != self._history_key:  # (a CycleRms compares by identity)
            self._history_key, self._history = key, self.values[-CYCLE_HISTORY:]
        return self._history
