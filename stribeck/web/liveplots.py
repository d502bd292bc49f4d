"""The live plots, in a panel of their own docked left: the last WINDOW_S of the loop on a
time axis relative to the newest sample, a red band over the time since a trip until it is
acknowledged, and the RMS error of every tracking cycle.

The x range is fixed at [-WINDOW_S, 0], so nothing the browser keeps between updates (its
zoom state, a panel hidden at zero width) can move the window off the data: viser keeps an
auto x range relative to the data's extent, and a plot once hidden kept an offset from it.
"""

from __future__ import annotations

import numpy as np
import viser.uplot as up

from stribeck.server.state import LoopState
from stribeck.web.inputs import Html
from stribeck.web.plots import AXES, PADDING, RollingEnvelope, live_plot, soft_range

WINDOW_S = 5.0
"""live plots show the last few seconds [s]"""
PLOT_BUCKETS = 600
"""min/max buckets over the window"""
PLOT_EVERY = 2
"""the plots are sent every PLOT_EVERY-th sync (15 Hz at a 30 Hz sync): they are the largest
messages the page gets, and every browser gets each one"""
PLOTS_WIDTH_PX = 640
"""the panel's width, docked left (the 3-D view takes what is left)"""
ASPECT = 5.0
"""width / height of each plot's canvas: all four plots fit a 720 px high window"""


def plot_time_html(t_end_s: float | None) -> str:
    when = "no data yet" if t_end_s is None else f"t = <b data-display='plot-t-end'>{t_end_s:.2f}</b> s"
    return (
        f"<div style='font-size:12px'>last {WINDOW_S:g} s of the loop, x axis relative to the newest sample "
        f"({when}, simulated); min/max of every 1e-4 s sample</div>"
    )


class LivePlots:
    def __init__(self, gui) -> None:
        self.panel = gui.add_panel()
        with self.panel.add_tab("Live plots"):
            self.plot_time = Html(gui, plot_time_html(None))
            self.plot_w = live_plot(
                gui, "velocity", ["omega [rps]", "omega_ref [rps]"], ["#d62728", "#333"], 1.0, WINDOW_S, ASPECT
            )
            self.plot_e = live_plot(
                gui, "error omega_ref - omega", ["error [rps]"], ["#9467bd"], 0.05, WINDOW_S, ASPECT
            )
            self.plot_u = live_plot(
                gui, "current", ["u [A]", "F_hat [A]"], ["#1f77b4", "#ff7f0e"], 0.05, WINDOW_S, ASPECT
            )
            self.rms_plot = gui.add_uplot(
                (np.zeros(0), np.zeros(0)),
                (
                    up.Series(label="cycle"),
                    up.Series(label="RMS [rps]", stroke="#2ca02c", width=2, points={"show": True, "size": 6}),
                ),
                title="tracking: RMS error per cycle (Table 1)",
                aspect=ASPECT,
                scales={"x": up.Scale(time=False, auto=True), "y": up.Scale(auto=True, range=soft_range(0.1))},
                axes=AXES,
                padding=PADDING,
            )
        self.panel.dock_left()
        self.panel.set_width(PLOTS_WIDTH_PX)
        self._env = RollingEnvelope(["omega", "omega_ref", "error", "u", "friction_hat"], WINDOW_S, PLOT_BUCKETS)
        self._rms_key = None
        self._tick = 0
        self._fresh = False
        self._trip_at: float | None = None

    def sync(self, st: LoopState, blocks: list) -> None:
        """New blocks (seq, trace) from the hub, and the state snapshot."""
        for _, tr in blocks:
            self._env.add(tr["t"], tr.signals)
        trip = st.trip
        trip_at = float(trip["at_s"]) if trip else None
        self._fresh = self._fresh or bool(blocks) or trip_at != self._trip_at
        self._trip_at = trip_at
        self._tick += 1
        if self._fresh and self._tick % PLOT_EVERY == 0 and self._env.t_end is not None:
            self._fresh = False
            self.plot_time.content = plot_time_html(self._env.t_end)
            for plot, names in (
                (self.plot_w, ["omega", "omega_ref"]),
                (self.plot_e, ["error"]),
                (self.plot_u, ["u", "friction_hat"]),
            ):
                x, *ys = self._env.line(names)
                band = np.zeros(x.size) if trip_at is None else (x >= trip_at - self._env.width).astype(float)
                # float32: half the bytes, and finer than the pixels
                plot.data = tuple(a.astype(np.float32) for a in (x - self._env.t_end, *ys, band))
        rms = st.cycle_rms_history_rps or []
        if (len(rms), st.mode) != self._rms_key:
            self._rms_key = (len(rms), st.mode)
            if rms:
                self.rms_plot.data = (np.arange(1, len(rms) + 1, dtype=float), np.asarray(rms, float))
