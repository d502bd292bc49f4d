"""Plot data for uPlot: a rolling min/max envelope drawn as one line through both extremes
of each bucket (so no peak between two pixels is lost), and the friction curve of Fig. 5."""

from __future__ import annotations

import itertools

import numpy as np

from core.network.model import forward


class RollingEnvelope:
    """The last ``window_s`` of some signals as min/max per bucket of fixed width [s]: each
    new block costs only its own samples, whatever the window holds."""

    def __init__(self, names: list[str], window_s: float, buckets: int) -> None:
        self.names, self.width = names, window_s / buckets
        self.cap = buckets
        self.t = np.full(buckets, np.nan)
        self.lo = {k: np.full(buckets, np.nan) for k in names}
        self.hi = {k: np.full(buckets, np.nan) for k in names}
        self.n = 0
        self._cur: int | None = None
        self.t_end: float | None = None
        """time of the newest sample [s]"""

    def clear(self) -> None:
        self.n, self._cur = 0, None

    def add(self, t: np.ndarray, cols: dict[str, np.ndarray]) -> None:
        if not t.size:
            return
        if self.t_end is not None and t[0] < self.t_end:  # time went back: a new time base
            self.clear()
        self.t_end = float(t[-1])
        idx = np.floor(t / self.width).astype(np.int64)
        starts = np.flatnonzero(np.diff(np.concatenate([[-1 if self._cur is None else self._cur], idx])) != 0)
        bounds = np.append(starts, idx.size)
        if bounds[0] != 0:  # the first samples continue the current bucket
            self._merge(slice(0, bounds[0]), cols)
        for a, b in itertools.pairwise(bounds):
            self._push(idx[a] * self.width)
            self._merge(slice(a, b), cols)
            self._cur = int(idx[a])

    def _push(self, t0: float) -> None:
        if self.n == self.cap:
            self.t[:-1] = self.t[1:]
            for d in (self.lo, self.hi):
                for k in self.names:
                    d[k][:-1] = d[k][1:]
            self.n -= 1
        self.t[self.n] = t0
        for k in self.names:
            self.lo[k][self.n], self.hi[k][self.n] = np.inf, -np.inf
        self.n += 1

    def _merge(self, sl: slice, cols) -> None:
        j = self.n - 1
        for k in self.names:
            v = cols[k][sl]
            if v.size:
                self.lo[k][j] = min(self.lo[k][j], float(v.min()))
                self.hi[k][j] = max(self.hi[k][j], float(v.max()))

    def line(self, names: list[str]) -> tuple[np.ndarray, ...]:
        """x ascending with min then max of each bucket, for one uPlot line per signal."""
        n = self.n
        x = np.empty(2 * n)
        x[0::2], x[1::2] = self.t[:n], self.t[:n] + self.width / 2
        out = [x]
        for k in names:
            v = np.empty(2 * n)
            v[0::2], v[1::2] = self.lo[k][:n], self.hi[k][:n]
            out.append(v)
        return tuple(out)


def friction_curve(weights, ident_omega=None, ident_current=None) -> tuple[np.ndarray, ...]:
    """x = velocity [rps]; series: network F_hat [A], identification points [A] (NaN elsewhere)."""
    grid = np.linspace(-15, 15, 601)
    grid = np.union1d(grid, np.concatenate([-np.geomspace(1e-3, 1, 60), np.geomspace(1e-3, 1, 60)]))
    pts = np.full(grid.size, np.nan)
    if ident_omega is not None and len(ident_omega):
        x = np.union1d(grid, ident_omega)
        pts = np.full(x.size, np.nan)
        pts[np.searchsorted(x, ident_omega)] = ident_current
        grid = x
    return grid, forward(weights, grid, grid), pts
