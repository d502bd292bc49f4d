"""The tracking criterion, one accumulator for every user: the RMS of the velocity error
over each cycle of the reference, as samples arrive (the loop thread, block by block), over
a whole run (:func:`stribeck.core.experiments.track.track`) or over part of one (the viewer)."""

from __future__ import annotations

import itertools
import math

import numpy as np

EDGE = 1e-9
"""[cycles]: a sample this close below a cycle boundary counts to the next cycle"""


class CycleRms:
    """RMS of ``omega_ref - omega`` [rps] per cycle [k T, (k+1) T) of the reference's own
    time ``t_ref`` [s] (time since it started). A cycle is closed when a sample of a later
    one arrives, or by :meth:`close_if_complete`. ``keep``: hold only the latest ``keep``
    values (at least; the live loop's, which at max speed closes hundreds of cycles a second);
    ``count`` and ``mean_rps`` still cover every closed cycle."""

    def __init__(self, period_s: float, keep: int | None = None) -> None:
        if not period_s > 0:
            raise ValueError(f"a cycle needs a positive period, got {period_s!r} s")
        self.period_s = float(period_s)
        self.keep = keep
        self.values: list[float] = []
        """the RMS of each closed cycle [rps], in order (the latest ``keep`` or more of them)"""
        self.count = 0
        """cycles closed so far"""
        self._rms_sum = 0.0  # of every closed cycle's RMS [rps]
        self.first_index: int | None = None
        """the index of the first cycle seen (cycles before it have no samples here)"""
        self._index: int | None = None
        self._sum = 0.0
        self._n = 0

    def add(self, t_ref_s: np.ndarray, error_rps: np.ndarray) -> list[int]:
        """Add samples (``t_ref_s`` non-decreasing); returns the positions in them where a new cycle starts."""
        if not len(t_ref_s):
            return []
        t_ref_s = np.asarray(t_ref_s)
        e2 = np.asarray(error_rps, float) ** 2
        first, last = self._cycle_of(t_ref_s[[0, -1]])
        if self._index is not None and self._index == first == last:
            self._sum += float(e2.sum())  # the cycle is monotone in t: all of them in the open cycle
            self._n += len(e2)
            return []
        idx = self._cycle_of(t_ref_s)
        prev = -1 if self._index is None else self._index
        starts = [int(i) for i in np.flatnonzero(np.diff(np.concatenate([[prev], idx])) != 0)]
        bounds = [*starts, len(idx)] if starts and starts[0] == 0 else [0, *starts, len(idx)]
        for a, b in itertools.pairwise(bounds):
            j = int(idx[a])
            if self._index is not None and j != self._index:
                self._close()
            if self._index is None:
                self._index, self._sum, self._n = j, 0.0, 0
                if self.first_index is None:
                    self.first_index = j
            self._sum += float(e2[a:b].sum())
            self._n += b - a
        return starts

    def _cycle_of(self, t_ref_s: np.ndarray) -> np.ndarray:
        """The cycle index of each time [s]."""
        return np.floor(t_ref_s / self.period_s + EDGE).astype(np.int64)

    def _close(self) -> None:
        if self._n:
            rms = math.sqrt(self._sum / self._n)
            self.values.append(rms)
            self.count += 1
            self._rms_sum += rms
            if self.keep is not None and len(self.values) > 2 * self.keep:
                del self.values[: -self.keep]
        self._index, self._sum, self._n = None, 0.0, 0

    def close_if_complete(self, t_last_s: float, dt_s: float) -> None:
        """Close the current cycle if its last sample (at ``t_last_s`` [s], one every ``dt_s``)
        is the last one it can hold."""
        if self._index is not None and t_last_s + dt_s >= (self._index + 1) * self.period_s * (1 - EDGE):
            self._close()

    @property
    def mean_rps(self) -> float | None:
        """the mean of every closed cycle's RMS [rps]; None before the first"""
        return self._rms_sum / self.count if self.count else None
