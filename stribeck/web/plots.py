"""Plots for uPlot in viser: a rolling min/max envelope drawn as one line through both
extremes of each bucket (so no peak between two pixels is lost), the friction curve of
Fig. 5, and the plot widgets with readable axes."""

from __future__ import annotations

import itertools

import numpy as np
import viser.uplot as up

from stribeck.core.network.model import forward

LIN = {"x": up.Scale(time=False, auto=True), "y": up.Scale(auto=True)}
"""uPlot treats x as a date unless told"""
AXES = (up.Axis(space=60, size=28, gap=2, ticks={"size": 5}), up.Axis(space=22, size=64))
"""x, y: more ticks than uPlot's default, short x ticks and a low x gutter (plots are
flat: four fit a low window), a y gutter wide enough for '-12.5'"""
PADDING = (10, 24, 0, 0)
"""[top, right, bottom, left] px: uPlot draws the top y tick's label centred on the plot's
top edge, and viser's default top padding of 0 cuts it in half"""
TRIP_SCALE = "trip"
"""the trip band's own y scale, [0, 1]: the band spans the plot whatever the signal's range"""
TRIP_FILL = "rgba(201, 42, 42, 0.22)"
"""stribeck.web.safety's banner red, see-through"""


def soft_range(half: float) -> dict:
    """uPlot's range config: pad the data by 10 %, and span at least [-half, half] (a flat
    signal gets a readable axis, not uPlot's 0-100)."""
    return {"min": {"pad": 0.1, "soft": -half, "mode": 2}, "max": {"pad": 0.1, "soft": half, "mode": 2}}


def trip_series() -> up.Series:
    """A red band where its data is 1 (since a trip), on a scale of its own: 0 elsewhere
    fills nothing."""
    return up.Series(label="tripped", scale=TRIP_SCALE, stroke="rgba(0, 0, 0, 0)", width=0, fill=TRIP_FILL, fillTo=0)


def live_plot(gui, title: str, labels: list[str], colors: list[str], half: float, window_s: float, aspect: float):
    """A live plot: t - t_newest [s] in the fixed range [-window_s, 0] against one line per
    label and, last, the trip band (0 or 1 per sample, see :func:`trip_series`); ``half``
    the least half-span of its y axis [the signal's unit]."""
    z = np.array([-window_s, 0.0])
    series = (
        up.Series(label="t - now [s]"),
        *(up.Series(label=lb, stroke=c, width=1.5) for lb, c in zip(labels, colors, strict=True)),
        trip_series(),
    )
    scales = {
        "x": up.Scale(time=False, auto=False, range=(-window_s, 0.0)),
        "y": up.Scale(auto=True, range=soft_range(half)),
        TRIP_SCALE: up.Scale(auto=False, range=(0.0, 1.0)),
    }
    data = (z, *[np.zeros(2) for _ in labels], np.zeros(2))
    return gui.add_uplot(data, series, title=title, aspect=aspect, scales=scales, axes=AXES, padding=PADDING)


def time_plot(
    gui, title: str, labels: list[str], colors: list[str], aspect: float, width: float = 1.5, visible: bool = True
):
    """A time plot: t [s] against one line per label."""
    z = np.zeros(2)
    series = (
        up.Series(label="t [s]"),
        *(up.Series(label=lb, stroke=c, width=width) for lb, c in zip(labels, colors, strict=True)),
    )
    return gui.add_uplot(
        (z, *[z for _ in labels]),
        series,
        title=title,
        aspect=aspect,
        scales=LIN,
        axes=AXES,
        padding=PADDING,
        visible=visible,
    )


def set_data(plot, data: tuple[np.ndarray, ...]) -> None:
    """Data with gaps (NaN) and a y axis fitted to its finite values. uPlot takes NaN for a
    number: its own auto range over a series with a gap comes out NaN and nothing is drawn;
    the canvas skips the NaN points of a fixed range."""
    ys = np.concatenate([np.asarray(a, float).ravel() for a in data[1:]]) if len(data) > 1 else np.zeros(0)
    ys = ys[np.isfinite(ys)]
    lo, hi = (float(ys.min()), float(ys.max())) if ys.size else (-1.0, 1.0)
    pad = 0.08 * (hi - lo) if hi > lo else max(abs(hi), 1e-3) * 0.5
    plot.scales = {"x": up.Scale(time=False, auto=True), "y": up.Scale(auto=False, range=(lo - pad, hi + pad))}
    plot.data = data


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
