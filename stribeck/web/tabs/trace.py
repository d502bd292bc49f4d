"""The Trace tab: arm a TRACE capture and see its state; the recordings folder: download as
MCAP or CSV, delete, and the viewer (one recording, or two overlaid, with the RMS of each
full tracking cycle). Reading and converting recordings runs in the panel's worker process."""

from __future__ import annotations

import numpy as np
import viser.uplot as up
from pydantic import ValidationError

from stribeck.core.errors import DataError
from stribeck.core.names import CAPTURE_SIGNALS, MODES
from stribeck.core.recording.export import export_bytes
from stribeck.core.recording.store import Store
from stribeck.core.recording.view import view as view_recordings
from stribeck.server import commands as cm
from stribeck.server.state import LoopState
from stribeck.web.context import Ctx
from stribeck.web.inputs import Html, NumberField
from stribeck.web.plots import LIN, set_data
from stribeck.web.text import table_html

NONE = "(none)"
DEFAULT_LENGTH_S = 6.0
"""a capture's default length [s]: two of the paper's 2.513 s cycles, so it holds one whole
tracking cycle wherever it starts and the viewer shows its RMS"""


class TraceTab:
    def __init__(self, ctx: Ctx, gui) -> None:
        self.ctx, self.store = ctx, Store(ctx.recordings)
        with gui.add_folder("Capture"):
            self._build_capture(gui)
        with gui.add_folder("Recordings"):
            self._build_recordings(gui)
        ctx.on_recordings_changed(lambda select: self.refresh())
        self._known: set[str] = set()

    def _build_capture(self, gui) -> None:
        self.cap_signals = {s: gui.add_checkbox(s, s in ("u", "omega", "omega_ref", "x")) for s in CAPTURE_SIGNALS}
        self.cap_decim = NumberField(gui, "Decimation", 1, lo=1, hi=10000, integer=True)
        self.cap_len = NumberField(gui, "Length [s]", DEFAULT_LENGTH_S, lo=0.001, hi=3600.0)
        self.cap_pre = NumberField(gui, "Pre-trigger [s]", 0.0, lo=0.0, hi=10.0)
        self.cap_trig = gui.add_dropdown("Trigger", ("immediate", "level", "mode", "cycle"), initial_value="immediate")
        self.cap_sig = gui.add_dropdown("Level signal", CAPTURE_SIGNALS, initial_value="omega", visible=False)
        self.cap_level = NumberField(gui, "Level", 0.0, visible=False)
        self.cap_edge = gui.add_dropdown("Edge", ("rising", "falling", "either"), initial_value="rising", visible=False)
        self.cap_mode = gui.add_dropdown("Mode to", MODES, initial_value="track", visible=False)
        self.cap_trig.on_update(lambda e: self._show_trigger_fields())
        self.cap_repeat = NumberField(gui, "Repeat", 1, lo=1, hi=1000, integer=True)
        self.cap_label = gui.add_text("Label", "panel")
        gui.add_button("Arm capture").on_click(self._on_arm)
        self.cap_status = gui.add_markdown("no capture")

    def _show_trigger_fields(self) -> None:
        kind = self.cap_trig.value
        self.cap_sig.visible = self.cap_level.visible = self.cap_edge.visible = kind == "level"
        self.cap_mode.visible = kind == "mode"

    def _on_arm(self, e) -> None:
        kind = self.cap_trig.value
        trig = {"kind": kind}
        if kind == "level":
            trig |= {"signal": self.cap_sig.value, "edge": self.cap_edge.value}
        elif kind == "mode":
            trig |= {"to": self.cap_mode.value}
        try:
            if kind == "level":
                trig["level"] = self.cap_level.typed()
            typed = {
                "decimation": int(self.cap_decim.typed()),
                "length_s": self.cap_len.typed(),
                "pretrigger_s": self.cap_pre.typed(),
                "repeat": int(self.cap_repeat.typed()),
            }
        except ValueError as exc:
            self.ctx.notify(e.client, "Refused", str(exc))
            return
        try:
            req = cm.CaptureRequest.model_validate(
                {
                    "signals": [s for s, h in self.cap_signals.items() if h.value],
                    **typed,
                    "trigger": trig,
                    "label": self.cap_label.value,
                }
            )
        except ValidationError as exc:
            self.ctx.notify(e.client, "Refused", str(exc.errors()[0]["msg"]))
            return
        r = self.ctx.send(e.client, req)
        if r:
            self.ctx.notify(e.client, "Capture", f"capture {r['id']} armed", error=False)

    def _build_recordings(self, gui) -> None:
        self.rec_list = gui.add_dropdown("Recording", (NONE,), initial_value=NONE)
        self.rec_other = gui.add_dropdown("Overlay with", (NONE,), initial_value=NONE)
        gui.add_button("Refresh list").on_click(lambda e: self.ctx.recordings_changed())
        gui.add_button("Download MCAP").on_click(lambda e: self._download(e.client, "mcap"))
        for fmt, label in (("csv", "CSV"), ("mf4", "MF4 (ASAM MDF 4)"), ("mat", "MAT (MATLAB)")):
            gui.add_button(f"Download {label}").on_click(lambda e, fmt=fmt: self._download(e.client, fmt))
        gui.add_button("Open in viewer").on_click(self._on_view)
        gui.add_button("Delete", color="red").on_click(self._on_delete)
        z = np.zeros(2)
        self.viewer = gui.add_uplot(
            (z, z, z),
            (
                up.Series(label="t - alignment [s]"),
                up.Series(label="omega A [rps]", stroke="#d62728"),
                up.Series(label="omega B [rps]", stroke="#1f77b4"),
            ),
            title="recording viewer",
            aspect=1.8,
            visible=False,
            scales=LIN,
        )
        self.viewer_rms = Html(gui, "")

    def refresh(self) -> None:
        names = self.store.names(newest_first=True) or [NONE]
        self.rec_list.options = tuple(names)
        self.rec_list.value = self.rec_list.value if self.rec_list.value in names else names[0]
        # the overlay stays "(none)" until the user picks a second recording
        self.rec_other.options = (NONE, *[n for n in names if n != NONE])
        if self.rec_other.value not in self.rec_other.options:
            self.rec_other.value = NONE

    def _selected(self, client, name: str):
        try:
            return self.store.path(name)
        except (ValueError, DataError):
            self.ctx.notify(client, "Recordings", "choose a recording first", error=False)
            return None

    def _download(self, client, fmt: str) -> None:
        """The chosen recording as it is (mcap) or converted (EXPORT_FORMATS)."""
        path = self._selected(client, self.rec_list.value)
        if path is None or client is None:
            return
        if fmt == "mcap":
            client.send_file_download(path.name, path.read_bytes(), save_immediately=True)
            return
        try:
            data = self.ctx.offload(export_bytes, path, fmt)
        except DataError as exc:
            self.ctx.notify(client, "Recordings", str(exc))
            return
        client.send_file_download(f"{path.name[:-5]}.{fmt}", data, save_immediately=True)

    def _on_delete(self, e) -> None:
        path = self._selected(e.client, self.rec_list.value)
        if path is not None and self.ctx.allowed(e.client):
            self.store.delete(path.name)
            self.ctx.recordings_changed()

    def _on_view(self, e) -> None:
        paths = []
        for n in dict.fromkeys([self.rec_list.value, self.rec_other.value]):  # the same one once
            if n == NONE:
                continue
            path = self._selected(e.client, n)
            if path is None:
                return
            paths.append(path)
        if not paths:
            return
        try:
            v = self.ctx.offload(view_recordings, paths)
        except DataError as exc:
            self.ctx.notify(e.client, "Viewer", str(exc))
            return
        series = list(v["series"])
        while len(series) < 2:
            series.append(np.full(v["t"].size, np.nan))
        set_data(self.viewer, (v["t"], *series[:2]))
        self.viewer.visible = True
        rows = [
            (
                r["name"],
                r["label"],
                r["aligned"],
                str(len(r["rms"])) if r["rms"] else "-",
                ", ".join(f"{c:.3f}" for c in r["rms"][:20]) if r["rms"] else r["why"],
            )
            for r in v["rows"]
        ]
        self.viewer_rms.content = table_html(
            ("recording", "signal", "aligned", "cycles", "RMS per cycle [rps]"), rows, numeric=(3,)
        )

    def sync(self, st: LoopState) -> None:
        caps = st.captures or []
        if not caps:
            return
        self.cap_status.content = "\n".join(
            f"- #{c['id']} {c['label'] or ''}: **{c['state']}**"
            + (f" - {c['reason']}" if c["reason"] else "")
            + (f" - {c['recording']}" if c["recording"] else "")
            for c in caps[-5:]
        )
        done = {n for c in caps for n in c["recordings"]}
        if done - self._known:
            self._known |= done
            self.ctx.recordings_changed()
