"""STOP and the trip, in a small panel of their own docked above the control panel: the
control panel scrolls, and a trip seen only at its top went unseen from the bottom of a
long tab. The banner (reason, time, detail) and its Acknowledge button show until the trip
is acknowledged."""

from __future__ import annotations

import html

from stribeck.server import commands as cm
from stribeck.server.state import LoopState
from stribeck.web.context import Ctx
from stribeck.web.inputs import Html

TRIP_RED = "#c92a2a"
"""the banner's background, the plots' band and the 3-D rig's tint agree"""


def trip_html(trip: dict | None) -> str:
    """The banner, in an element that marks the panel (stribeck.web.style sizes its dock cell by it)."""
    if not trip:
        return "<div data-panel='safety' data-display='no-trip' style='color:#868e96;font-size:12px'>no trip</div>"
    detail = html.escape(str(trip.get("detail") or ""))
    return (
        f"<div data-panel='safety' data-display='trip' style='background:{TRIP_RED};color:white;padding:6px 8px;"
        f"border-radius:4px;font-size:13px'><b>TRIP: {html.escape(str(trip['reason']))}</b>"
        f" at t = {trip['at_s']:.3f} s{' - ' + detail if detail else ''}. The rig is stopped (current 0).</div>"
    )


class SafetyPanel:
    def __init__(self, ctx: Ctx, gui) -> None:
        self.panel = gui.add_panel()
        with self.panel.add_tab("Safety"):
            stop = gui.add_button("STOP", color="red", hint="stop whatever runs: current 0, the rig idle")
            stop.on_click(lambda e: ctx.send(e.client, cm.StopOp(op="stop")))
            self.banner = Html(gui, trip_html(None))
            self.ack = gui.add_button("Acknowledge trip", color="red", visible=False)
            self.ack.on_click(lambda e: ctx.send(e.client, cm.AckTripOp(op="ack_trip")))
        self.panel.dock_above(gui.main_panel)
        self._trip: object = None
        """the trip last shown (None: none)"""

    def sync(self, st: LoopState) -> None:
        trip = st.trip
        if trip == self._trip:  # a message to every browser only when it changes
            return
        self._trip = trip
        self.banner.content = trip_html(trip)
        self.ack.visible = bool(trip)
