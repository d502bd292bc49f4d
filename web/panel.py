"""The COCKPIT panel, built with viser: experiment control, gains, network, displays, live
plots, the 3-D rig, TRACE captures, recordings and their viewer, parameter sets, and the
sim-to-real gap diagnosis of a recording (its own worker thread, one at a time).

Threads: viser runs its own event loop thread and calls plain ``def`` callbacks on its
thread pool. Callbacks never touch the simulation: they build the same pydantic commands
as the API (:mod:`server.commands`) and submit them to the loop thread, which validates and
applies them. The sync thread (:meth:`Panel._sync`) reads the hub's snapshots and blocks and
sets the widgets; a callback fired by such an update sees the value already equals the
server's and does nothing. The GUI is shared by every browser, so a change made in one
page shows in all; with a token set, a browser must enter it before it may change anything.
"""

from __future__ import annotations

import dataclasses
import hmac
import html
import io
import logging
import math
import re
import shutil
import tempfile
import threading
import time
import typing
from pathlib import Path

import numpy as np
import viser
import viser.uplot as up
from pydantic import ValidationError

from core.control import GAIN_RANGES, GAIN_UNITS
from core.errors import DataError, StribeckError
from core.network.model import make_weights
from core.recording.csv_io import write_csv
from core.recording.mcap_io import csv_meta, read_recording
from core.standin import CATALOGUE, make_effect, parse_effect
from core.standin.scenarios import load_scenario, scenario_names
from server import commands as cm
from server.capture import RECORDING_NAME
from server.hub import Hub
from server.loop_thread import CommandError, LoopThread
from server.paramsets import ParamSets, diff
from web.inputs import LiveInput
from web.plots import RollingEnvelope, friction_curve
from web.scene import RigScene

log = logging.getLogger("stribeck.panel")
_UNSET = object()

WINDOW_S = 5.0
"""live plots show the last few seconds"""
PLOT_BUCKETS = 600
MAIN_WIDTH_PX = 470
"""the control panel, docked right: the tabs fit one row"""
PLOTS_WIDTH_PX = 640
"""the live plots' panel, docked left (the 3-D view takes what is left)"""
SYNC_HZ = 20.0
SCENE_EVERY = 2
"""the 3-D view moves at SYNC_HZ / SCENE_EVERY: every change re-renders it in every browser"""
LIN = {"x": up.Scale(time=False, auto=True), "y": up.Scale(auto=True)}
"""uPlot treats x as a date unless told"""
SIGNALS = list(typing.get_args(cm.SignalName))
GAIN_STEPS = {"kp": 1e-4, "ki": 1e-3, "kd": 1e-4, "n": 1.0, "kv": 1.0}
SLIDER_MAX = {
    ("pid", "kp"): 0.1,
    ("pid", "ki"): 1.0,
    ("pid", "kd"): 0.05,
    ("pid", "n"): 1000.0,
    ("pi", "kp"): 1.0,
    ("pi", "ki"): 50.0,
    ("nfl", "kp"): 5000.0,
    ("nfl", "kv"): 2000.0,
}
"""slider spans (the number fields beside them accept the full validated range)"""
DIAGNOSE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,150}\.(mcap|csv)$")
"""what the Diagnose tab lists from the recordings folder"""
UPLOAD_MAX_BYTES = 50 * 1024 * 1024
PLOT_POINTS = 4000
"""the diagnosis plots are decimated to about this many points"""


class _CancelledError(Exception):
    """the panel stopped while a diagnosis ran"""


def safe_upload_name(name: str) -> str:
    """The name an uploaded CSV is saved under: no path separators, only [A-Za-z0-9._-]
    (other characters dropped), a .csv suffix; a ValueError says why not."""
    if not name or "/" in name or "\\" in name or "\0" in name:
        raise ValueError(f"{name!r}: a file name without path separators is needed")
    kept = re.sub(r"[^A-Za-z0-9._-]", "", name).lstrip("._-")
    if not kept.lower().endswith(".csv") or len(kept) <= 4:
        raise ValueError(f"{name!r}: only .csv files can be uploaded")
    kept = kept[:-4][:140] + ".csv"  # room for a -N suffix
    if not DIAGNOSE_NAME.match(kept):
        raise ValueError(f"{name!r}: not a usable file name")
    return kept


class Panel:
    def __init__(
        self, lt: LoopThread, hub: Hub, *, host: str, port: int, token: str | None, recordings: Path, paramsets: Path
    ) -> None:
        self.lt, self.hub, self.token = lt, hub, token
        self.recordings, self.sets = Path(recordings), ParamSets(paramsets)
        self.server = viser.ViserServer(host=host, port=port, label="stribeck", verbose=False)
        self.server.gui.configure_theme(dark_mode=False, show_logo=False)
        self._authorized: set[int] = set()
        self._stop = threading.Event()
        self._env = RollingEnvelope(["omega", "omega_ref", "error", "u", "friction_hat"], WINDOW_S, PLOT_BUCKETS)
        self._seq = hub.seq
        self._last_ident = None
        self._synced: dict = {}
        self._rig_text = "rig: nominal"
        self._tick = 0
        self._diag_lock = threading.Lock()
        self._upload_lock = threading.Lock()
        self._diag_doc: dict | None = None
        self._diag_images: list = []
        self.scene = RigScene(self.server)
        self._build()
        self._thread = threading.Thread(target=self._sync, name="stribeck-panel-sync", daemon=True)
        self._thread.start()

    @property
    def port(self) -> int:
        return self.server.get_port()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5)
        self.server.stop()

    # --- the command path --------------------------------------------------------------
    def _allowed(self, client) -> bool:
        if not self.token or (client is not None and client.client_id in self._authorized):
            return True
        if client is not None:
            client.add_notification(
                "Refused",
                "This server needs the token: enter it under Experiment > Access.",
                color="red",
                auto_close_seconds=5.0,
            )
        return False

    def _send(self, client, command) -> dict | None:
        """Submit through the loop's validated path; errors come back as a visible message."""
        if not self._allowed(client):
            return None
        try:
            applied = self.lt.submit(command, source="panel").result(10)
            return {"applied_at_s": applied.applied_at_s, **applied.detail}
        except (CommandError, StribeckError, ValueError) as exc:
            if client is not None:
                client.add_notification("Refused", str(exc), color="red", auto_close_seconds=6.0)
            return None

    def _patch(self, client, **fields) -> dict | None:
        try:
            patch = cm.ParamsPatch.model_validate(fields)
        except ValidationError as exc:
            msg = "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors()[:3])
            if client is not None:
                client.add_notification("Refused", msg, color="red", auto_close_seconds=6.0)
            return None
        return self._send(client, patch)

    def _patch_error(self, client, **fields) -> str | None:
        """A parameter patch from a live input: None when applied, else why it was refused
        (the input shows it beside itself and notifies the client)."""
        if self.token and (client is None or client.client_id not in self._authorized):
            return "this server needs the token: enter it under Experiment > Access"
        try:
            self.lt.submit(cm.ParamsPatch.model_validate(fields), source="panel").result(10)
        except ValidationError as exc:
            return "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors()[:3])
        except (CommandError, StribeckError, ValueError) as exc:
            return str(exc)
        return None

    # --- layout ------------------------------------------------------------------------
    def _build(self) -> None:
        gui = self.server.gui
        gui.main_panel.dock_right()
        gui.main_panel.set_width(MAIN_WIDTH_PX)
        gui.add_markdown("**stribeck** - simulated robot drive with friction")
        self._build_header(gui)
        self.display = gui.add_html(self._display_html({}))
        tabs = gui.add_tab_group()
        with tabs.add_tab("Experiment"):
            self._build_experiment(gui)
        with tabs.add_tab("Gains"):
            self._build_gains(gui)
        with tabs.add_tab("Network"):
            self._build_network(gui)
        with tabs.add_tab("Trace"):
            self._build_capture(gui)
            self._build_recordings(gui)
        with tabs.add_tab("Sets"):
            self._build_sets(gui)
        with tabs.add_tab("Diagnose"):
            self._build_diagnose(gui)
        # the live plots in a panel of their own, docked left and wide enough to read
        self.plots_panel = gui.add_panel()
        with self.plots_panel.add_tab("Live plots"):
            self._build_plots(gui)
        self.plots_panel.dock_left()
        self.plots_panel.set_width(PLOTS_WIDTH_PX)
        self._refresh_recordings()

    def _build_header(self, gui) -> None:
        """Seen from every tab: what runs now, and a trip until it is acknowledged."""
        self.trip_banner = gui.add_html("", visible=False)
        self.trip_ack = gui.add_button("Acknowledge trip", color="red", visible=False)
        self.trip_ack.on_click(lambda e: self._send(e.client, cm.AckTripOp(op="ack_trip")))
        self.status = gui.add_html(self._status_html({}))

    def _build_experiment(self, gui) -> None:
        self.mode_buttons = gui.add_button_group("Mode", ("Identify", "Train", "Track"))
        self.mode_buttons.on_click(lambda e: self._send(e.client, cm.ModeRequest(mode=e.target.value.lower())))
        self.stop_button = gui.add_button("STOP", color="red", icon=None)
        self.stop_button.on_click(lambda e: self._send(e.client, cm.StopOp(op="stop")))
        self.home_button = gui.add_button("Home")
        self.home_button.on_click(lambda e: self._send(e.client, cm.HomeOp(op="home")))
        self.controller = gui.add_dropdown(
            "Controller for Track",
            ("pid", "nfl", "pi", "open_loop"),
            initial_value="nfl",
            hint="the controller Track runs; the header shows the one running now",
        )
        self.controller.on_update(self._on_controller)
        self.ref_kind = gui.add_dropdown("Reference", ("paper", "sine", "constant", "step"), initial_value="paper")
        self.ref_amp = gui.add_number("Amplitude [rps]", 12.0, min=-25.0, max=25.0, step=0.1)
        self.ref_freq = gui.add_number("Frequency [rad/s]", 2.5, min=0.01, max=200.0, step=0.01)
        self.ref_value = gui.add_number("Value [rps]", 1.0, min=-25.0, max=25.0, step=0.1)
        self.ref_at = gui.add_number("Step at [s]", 0.0, min=0.0, max=1e4, step=0.1)
        apply_ref = gui.add_button("Apply reference")
        apply_ref.on_click(self._on_reference)
        self.speed = gui.add_button_group("Speed", ("x1", "x10", "max"))
        self.speed.on_click(lambda e: self._patch(e.client, speed=e.target.value.lstrip("x")))
        self.u_ref = LiveInput(
            gui,
            "Open-loop current [A]",
            lo=-cm.U_REF_LIMIT_A,
            hi=cm.U_REF_LIMIT_A,
            step=0.001,
            what="u_ref_A",
            submit=lambda client, v: self._patch_error(client, u_ref_A=v),
        )
        gui.add_markdown("**Identification**")
        self.ident_bar = gui.add_progress_bar(0.0)
        gui.add_markdown("**Training** (Levenberg-Marquardt)")
        self.train_bar = gui.add_progress_bar(0.0)
        self.train_text = gui.add_markdown("not trained")
        apply_trained = gui.add_button("Apply trained weights")
        apply_trained.on_click(lambda e: self._send(e.client, cm.ApplyTrainingOp(op="apply_training")))
        self.trip_text = gui.add_markdown("")
        with gui.add_folder("Rig", expand_by_default=False):
            self.rig_choice = gui.add_dropdown("Rig", ("nominal", *scenario_names()), initial_value="nominal")
            self.rig_effects = gui.add_text("Effects", "")
            gui.add_markdown(
                "effects: `NAME[:key=value,...]` separated by `;`, e.g. `cogging:amplitude_A=0.02; backlash`"
            )
            apply_rig = gui.add_button("Apply rig")
            apply_rig.on_click(self._on_rig)
            self.rig_text = gui.add_markdown("rig: **nominal**")
        self.animate = gui.add_checkbox(
            "Animate 3-D view",
            True,
            hint="every move re-renders the scene in every browser; pause it on a machine without a GPU",
        )
        if self.token:
            with gui.add_folder("Access"):
                tok = gui.add_text("Token", "")
                tok.on_update(lambda e: self._on_token(e, tok))

    def _on_rig(self, e) -> None:
        """The stand-in of the chosen scenario plus the typed effects (none: the nominal rig)."""
        try:
            effects = {x.name: x.params() for x in map(parse_effect, filter(None, self.rig_effects.value.split(";")))}
        except StribeckError as exc:
            if e.client is not None:
                e.client.add_notification("Refused", str(exc), color="red", auto_close_seconds=6.0)
            return
        choice = self.rig_choice.value
        doc: dict = {"fidelity": "nominal" if choice == "nominal" and not effects else "standin"}
        if choice != "nominal":
            doc["scenario"] = choice
        if effects:
            doc["effects"] = effects
        self._patch(e.client, rig=doc)

    def _on_token(self, e, handle) -> None:
        if e.client is None:
            return
        if hmac.compare_digest(handle.value.encode(), (self.token or "").encode()):
            self._authorized.add(e.client.client_id)
            e.client.add_notification(
                "Access", "Token accepted: this page may change the experiment.", auto_close_seconds=3.0
            )

    def _on_controller(self, e) -> None:
        if e.client is None:  # the sync thread showing the server's choice
            return
        if e.target.value != self.hub.state().get("params", {}).get("controller"):
            self._patch(e.client, controller=e.target.value)

    def _on_reference(self, e) -> None:
        kind = self.ref_kind.value
        doc = {"kind": kind}
        if kind == "sine":
            doc |= {"amplitude_rps": self.ref_amp.value, "frequency_rad_s": self.ref_freq.value}
        elif kind == "constant":
            doc |= {"value_rps": self.ref_value.value}
        elif kind == "step":
            doc |= {"value_rps": self.ref_value.value, "at_s": self.ref_at.value}
        self._patch(e.client, reference=doc)

    def _current(self, what: str):
        p = self.hub.state().get("params", {})
        node = p
        for part in what.split("."):
            if not isinstance(node, dict) or part not in node:
                return None
            node = node[part]
        return node

    def _build_gains(self, gui) -> None:
        """One slider per gain (typed values too); its track grows for values beyond it."""
        self.gain_inputs: dict[tuple[str, str], LiveInput] = {}
        self.gain_folders = {}
        for ctrl in ("pid", "pi", "nfl"):
            with gui.add_folder(f"{ctrl.upper()} gains") as folder:
                self.gain_folders[ctrl] = folder
                for g, (lo, hi) in GAIN_RANGES[ctrl].items():
                    self.gain_inputs[ctrl, g] = LiveInput(
                        gui,
                        f"{g} [{GAIN_UNITS[ctrl][g]}]",
                        lo=lo,
                        hi=hi,
                        step=GAIN_STEPS[g],
                        span=(lo, SLIDER_MAX[ctrl, g]),
                        what=f"{ctrl} {g}",
                        hint=f"[{lo:g}, {hi:g}] {GAIN_UNITS[ctrl][g]}; type a value beyond the track to grow it",
                        submit=lambda client, v, c=ctrl, g=g: self._patch_error(client, gains={c: {g: v}}),
                    )
        with gui.add_folder("Presets"):
            for name in ("paper-sim", "paper-exp"):
                b = gui.add_button(name)
                b.on_click(lambda e, n=name: self._load_set(e.client, n))
            reset = gui.add_button("Reset to paper-sim")
            reset.on_click(lambda e: self._load_set(e.client, "paper-sim"))

    def _build_network(self, gui) -> None:
        names = ("Stribeck", "viscous", "sign")
        self.w1: dict[tuple[int, int], tuple] = {}
        with gui.add_folder("W1 [1/rps] and pruning"):
            for i in range(3):
                for j in range(2):
                    inp = "w_k" if j == 0 else "w_k-1"
                    on = gui.add_checkbox(f"{names[i]} <- {inp}", False)
                    on.on_update(lambda e, i=i, j=j, h=on: self._on_mask(e, i, j, h))
                    val = LiveInput(
                        gui,
                        f"W1[{i}][{j}]",
                        lo=-cm.W1_LIMIT,
                        hi=cm.W1_LIMIT,
                        step=1e-4,
                        submit=lambda client, v, i=i, j=j: self._weight_error(client, "W1", (i, j), v),
                    )
                    self.w1[i, j] = (on, val)
        with gui.add_folder("W2 [A]"):
            self.w2 = []
            for i in range(3):
                val = LiveInput(
                    gui,
                    f"W2[{i}] ({names[i]})",
                    lo=-cm.W2_LIMIT,
                    hi=cm.W2_LIMIT,
                    step=1e-4,
                    submit=lambda client, v, i=i: self._weight_error(client, "W2", (i,), v),
                )
                self.w2.append(val)
        self.curve = gui.add_uplot(
            friction_curve(self.lt.s.weights),
            (
                up.Series(label="omega [rps]"),
                up.Series(label="F_hat [A]", stroke="#1f77b4", width=2),
                up.Series(label="identification [A]", stroke="#000", width=0, points={"show": True, "size": 5}),
            ),
            title="friction curve F_hat(omega) (Fig. 5)",
            aspect=1.4,
            scales=LIN,
        )
        self._curve_key = None

    def _on_mask(self, e, i: int, j: int, handle) -> None:
        if e.client is None:  # the sync thread showing the server's mask
            return
        net = self._current("network")
        if net is None or bool(net["mask"][i][j]) == handle.value:
            return
        mask = [list(r) for r in net["mask"]]
        mask[i][j] = int(handle.value)
        self._patch(e.client, network={"mask": mask})

    def _weight_error(self, client, which: str, idx: tuple, v: float) -> str | None:
        net = self._current("network")
        if net is None:
            return "the server has not published its state yet"
        arr = np.array(net[which], dtype=float)
        arr[idx] = v
        return self._patch_error(client, network={which: arr.tolist()})

    def _build_plots(self, gui) -> None:
        """The last WINDOW_S of the loop, on a time axis relative to the newest sample: the x
        range is fixed at [-WINDOW_S, 0], so nothing the browser keeps between updates (its
        zoom state, a tab hidden at zero width) can move the window off the data."""
        self.plot_time = gui.add_html(self._plot_time_html(None))
        self.plot_w = _live_plot(gui, "velocity", ["omega [rps]", "omega_ref [rps]"], ["#d62728", "#333"], 1.0)
        self.plot_e = _live_plot(gui, "error omega_ref - omega", ["error [rps]"], ["#9467bd"], 0.05)
        self.plot_u = _live_plot(gui, "current", ["u [A]", "F_hat [A]"], ["#1f77b4", "#ff7f0e"], 0.05)
        self.rms_plot = gui.add_uplot(
            (np.zeros(1), np.full(1, np.nan)),
            (
                up.Series(label="cycle"),
                up.Series(label="RMS [rps]", stroke="#2ca02c", width=2, points={"show": True, "size": 6}),
            ),
            title="tracking: RMS error per cycle (Table 1)",
            aspect=2.6,
            scales={"x": up.Scale(time=False, auto=True), "y": up.Scale(auto=True, range=_soft_range(0.1))},
            axes=_AXES,
        )
        self._rms_key = None

    @staticmethod
    def _plot_time_html(t_end_s: float | None) -> str:
        when = "no data yet" if t_end_s is None else f"t = <b data-display='plot-t-end'>{t_end_s:.2f}</b> s"
        return (
            f"<div style='font-size:12px'>last {WINDOW_S:g} s of the loop, x axis relative to the newest sample "
            f"({when}, simulated); min/max of every 1e-4 s sample</div>"
        )

    def _build_capture(self, gui) -> None:
        self.cap_signals = {s: gui.add_checkbox(s, s in ("u", "omega", "omega_ref", "x")) for s in SIGNALS}
        self.cap_decim = gui.add_number("Decimation", 1, min=1, max=10000, step=1)
        self.cap_len = gui.add_number("Length [s]", 2.0, min=0.001, max=3600.0, step=0.1)
        self.cap_pre = gui.add_number("Pre-trigger [s]", 0.0, min=0.0, max=10.0, step=0.1)
        self.cap_trig = gui.add_dropdown("Trigger", ("immediate", "level", "mode", "cycle"), initial_value="immediate")
        self.cap_sig = gui.add_dropdown("Level signal", tuple(SIGNALS), initial_value="omega")
        self.cap_level = gui.add_number("Level", 0.0, min=-1e6, max=1e6, step=0.01)
        self.cap_edge = gui.add_dropdown("Edge", ("rising", "falling", "either"), initial_value="rising")
        self.cap_mode = gui.add_dropdown("Mode to", ("track", "identify", "train", "idle"), initial_value="track")
        self.cap_repeat = gui.add_number("Repeat", 1, min=1, max=1000, step=1)
        self.cap_label = gui.add_text("Label", "panel")
        arm = gui.add_button("Arm capture")
        arm.on_click(self._on_arm)
        self.cap_status = gui.add_markdown("no capture")

    def _on_arm(self, e) -> None:
        kind = self.cap_trig.value
        trig = {"kind": kind}
        if kind == "level":
            trig |= {"signal": self.cap_sig.value, "level": float(self.cap_level.value), "edge": self.cap_edge.value}
        elif kind == "mode":
            trig |= {"to": self.cap_mode.value}
        try:
            req = cm.CaptureRequest.model_validate(
                {
                    "signals": [s for s, h in self.cap_signals.items() if h.value],
                    "decimation": int(self.cap_decim.value),
                    "length_s": float(self.cap_len.value),
                    "pretrigger_s": float(self.cap_pre.value),
                    "trigger": trig,
                    "repeat": int(self.cap_repeat.value),
                    "label": self.cap_label.value,
                }
            )
        except ValidationError as exc:
            if e.client is not None:
                e.client.add_notification("Refused", str(exc.errors()[0]["msg"]), color="red", auto_close_seconds=6)
            return
        r = self._send(e.client, req)
        if r and e.client is not None:
            e.client.add_notification("Capture", f"capture {r['id']} armed", auto_close_seconds=3.0)

    def _build_recordings(self, gui) -> None:
        self.rec_list = gui.add_dropdown("Recording", ("(none)",), initial_value="(none)")
        self.rec_other = gui.add_dropdown("Overlay with", ("(none)",), initial_value="(none)")
        refresh = gui.add_button("Refresh list")
        refresh.on_click(lambda e: self._refresh_recordings())
        dl = gui.add_button("Download MCAP")
        dl.on_click(lambda e: self._download(e.client, csv=False))
        dlc = gui.add_button("Download CSV")
        dlc.on_click(lambda e: self._download(e.client, csv=True))
        view = gui.add_button("Open in viewer")
        view.on_click(self._on_view)
        delete = gui.add_button("Delete", color="red")
        delete.on_click(self._on_delete)
        self.rec_info = gui.add_markdown("")
        z = np.zeros(2)
        self.viewer = gui.add_uplot(
            (z, z, z),
            (
                up.Series(label="t - trigger [s]"),
                up.Series(label="omega A [rps]", stroke="#d62728"),
                up.Series(label="omega B [rps]", stroke="#1f77b4"),
            ),
            title="recording viewer",
            aspect=1.8,
            visible=False,
            scales=LIN,
        )
        self.viewer_rms = gui.add_markdown("")

    def _recording_names(self) -> list[str]:
        if not self.recordings.is_dir():
            return []
        return sorted(
            (p.name for p in self.recordings.glob("*.mcap") if RECORDING_NAME.match(p.name) and not p.is_symlink()),
            reverse=True,
        )

    def _refresh_recordings(self, select: str | None = None) -> None:
        names = self._recording_names() or ["(none)"]
        for dd in (self.rec_list, self.rec_other):
            keep = dd.value if dd.value in names else names[0]
            dd.options = tuple(names if dd is self.rec_list else ["(none)", *[n for n in names if n != "(none)"]])
            dd.value = keep if keep in dd.options else dd.options[0]
        if hasattr(self, "diag_list"):
            names = self._diagnose_names() or ["(none)"]
            keep = select if select in names else (self.diag_list.value if self.diag_list.value in names else names[0])
            self.diag_list.options = tuple(names)
            self.diag_list.value = keep

    def _selected(self, client, name: str) -> Path | None:
        path = self.recordings / name
        if name == "(none)" or not RECORDING_NAME.match(name) or path.is_symlink() or not path.is_file():
            if client is not None:
                client.add_notification("Recordings", "choose a recording first", auto_close_seconds=4.0)
            return None
        return path

    def _download(self, client, csv: bool) -> None:
        path = self._selected(client, self.rec_list.value)
        if path is None or client is None:
            return
        if not csv:
            client.send_file_download(path.name, path.read_bytes(), save_immediately=True)
            return
        try:
            rec = read_recording(path)
        except DataError as exc:
            client.add_notification("Recordings", str(exc), color="red", auto_close_seconds=6.0)
            return
        buf = io.StringIO()
        write_csv(rec.trace, buf, csv_meta(rec))
        client.send_file_download(path.name[:-5] + ".csv", buf.getvalue().encode(), save_immediately=True)

    def _on_delete(self, e) -> None:
        path = self._selected(e.client, self.rec_list.value)
        if path is not None and self._allowed(e.client):
            path.unlink()
            self._refresh_recordings()

    def _on_view(self, e) -> None:
        names = [self.rec_list.value, self.rec_other.value]
        traces, rms = [], []
        for n in names:
            if n == "(none)":
                continue
            path = self._selected(e.client, n)
            if path is None:
                return
            try:
                rec = read_recording(path)
            except DataError as exc:
                if e.client is not None:
                    e.client.add_notification("Viewer", str(exc), color="red", auto_close_seconds=6.0)
                return
            trig = next((ev["t"] for ev in rec.events if ev["kind"] == "trigger"), rec.trace["t"][0])
            traces.append((n, rec.trace, trig))
        if not traces:
            return
        grid = np.unique(np.concatenate([tr["t"] - trig for _, tr, trig in traces]))
        if grid.size > 4000:
            grid = np.linspace(grid[0], grid[-1], 4000)
        series = []
        for n, tr, trig in traces:
            sig = tr["omega"] if "omega" in tr.signals else next(iter(v for k, v in tr.signals.items() if k != "t"))
            series.append(np.interp(grid, tr["t"] - trig, sig, left=np.nan, right=np.nan))
            if "omega" in tr.signals and "omega_ref" in tr.signals:
                period = 2 * np.pi / 2.5
                e2 = (tr["omega_ref"] - tr["omega"]) ** 2
                idx = np.floor((tr["t"] - tr["t"][0]) / period).astype(int)
                cyc = [float(np.sqrt(e2[idx == j].mean())) for j in np.unique(idx)]
                rms.append(f"| {n} | {len(cyc)} | " + ", ".join(f"{c:.3f}" for c in cyc[:20]) + " |")
        while len(series) < 2:
            series.append(np.full(grid.size, np.nan))
        self.viewer.data = (grid, *series[:2])
        self.viewer.visible = True
        self.viewer_rms.content = (
            "| recording | cycles | RMS per cycle [rps] |\n|---|---|---|\n" + "\n".join(rms) if rms else ""
        )

    # --- diagnosis ---------------------------------------------------------------------
    def _build_diagnose(self, gui) -> None:
        gui.add_markdown(
            "Where does the simulation depart from a recording, and which unmodelled effect explains it? "
            "Recordings (.mcap, .csv) from the recordings folder, or an uploaded interchange CSV."
        )
        self.diag_list = gui.add_dropdown("Diagnose recording", ("(none)",), initial_value="(none)")
        refresh = gui.add_button("Refresh recordings")
        refresh.on_click(lambda e: self._refresh_recordings())
        upload = gui.add_upload_button("Upload CSV", mime_type=".csv,text/csv", hint="at most 50 MB")
        upload.on_upload(self._on_upload)
        run = gui.add_button("Run diagnosis")
        run.on_click(self._on_diagnose)
        self.diag_bar = gui.add_progress_bar(0.0)
        self.diag_status = gui.add_markdown("diagnosis: not run")
        self.diag_summary = gui.add_markdown("")
        self.diag_apply = gui.add_button("Apply found effect to the simulated rig", disabled=True)
        self.diag_apply.on_click(self._on_apply_diagnosis)
        self.diag_rank = gui.add_markdown("")
        self.diag_where = gui.add_markdown("")
        self.diag_missing = gui.add_markdown("")
        self.diag_residual = _plot(
            gui,
            "current residual (moving samples)",
            ["u - u_nominal [A]", "u - u_with_effects [A]"],
            ["#d62728", "#1f77b4"],
            1.8,
            width=1,
            visible=False,
        )
        self.diag_loop = _plot(
            gui,
            "closed loop: velocity",
            ["recording [rps]", "sim nominal [rps]", "sim with effects [rps]"],
            ["#333", "#d62728", "#1f77b4"],
            1.8,
            width=1,
            visible=False,
        )
        self.diag_figs = gui.add_folder("Report figures", visible=False, expand_by_default=False)

    def _diagnose_names(self) -> list[str]:
        if not self.recordings.is_dir():
            return []
        return sorted(
            (p.name for p in self.recordings.iterdir() if DIAGNOSE_NAME.match(p.name) and not p.is_symlink()),
            reverse=True,
        )

    def _notify(self, client, title: str, text: str, error: bool = True) -> None:
        if client is not None:
            client.add_notification(
                title, text, color="red" if error else None, auto_close_seconds=6.0 if error else 4.0
            )

    def _on_upload(self, e) -> None:
        """An uploaded CSV goes into the recordings folder under a safe name (never over an
        existing file) if it reads as an interchange CSV, and is selected."""
        if not self._allowed(e.client):
            return
        f = e.target.value
        try:
            name = safe_upload_name(f.name)
            if len(f.content) > UPLOAD_MAX_BYTES:
                raise ValueError(f"{f.name}: {len(f.content) / 1e6:.1f} MB, more than {UPLOAD_MAX_BYTES / 1e6:.0f} MB")
            if not f.content:
                raise ValueError(f"{f.name}: the file is empty")
        except ValueError as exc:
            self._notify(e.client, "Refused", str(exc))
            return
        from core.diagnosis.data import load

        self.recordings.mkdir(parents=True, exist_ok=True)
        tmp = self.recordings / f".upload-{threading.get_ident()}-{time.monotonic_ns()}.csv"
        try:
            tmp.write_bytes(f.content)
            load(tmp)  # refuse what the diagnosis could not read
            with self._upload_lock:
                stem, path, k = name[:-4], self.recordings / name, 1
                while path.exists() or path.is_symlink():
                    path, k = self.recordings / f"{stem}-{k}.csv", k + 1
                tmp.rename(path)
        except (StribeckError, ValueError, UnicodeDecodeError, OSError) as exc:
            tmp.unlink(missing_ok=True)
            self._notify(e.client, "Refused", f"{f.name}: {exc}")
            return
        self._refresh_recordings(select=path.name)
        self._notify(e.client, "Diagnose", f"uploaded as {path.name}", error=False)

    def _diagnose_path(self, client) -> Path | None:
        name = self.diag_list.value
        path = self.recordings / name
        if name == "(none)" or not DIAGNOSE_NAME.match(name) or path.is_symlink() or not path.is_file():
            self._notify(client, "Diagnose", "choose a recording first (Refresh recordings)", error=False)
            return None
        return path

    def _on_diagnose(self, e) -> None:
        if not self._allowed(e.client):
            return
        path = self._diagnose_path(e.client)
        if path is None:
            return
        if not self._diag_lock.acquire(blocking=False):
            self._notify(e.client, "Diagnose", "a diagnosis is already running; wait for it to finish", error=False)
            return
        self._diag_doc = None
        self.diag_apply.disabled = True
        self.diag_bar.value = 0.0
        self.diag_bar.animated = True
        self.diag_status.content = f"diagnosis of **{path.name}**: starting"
        threading.Thread(
            target=self._diagnose_worker, args=(path, e.client), name="stribeck-panel-diagnose", daemon=True
        ).start()

    def _diagnose_worker(self, path: Path, client) -> None:
        """Runs in its own thread (the lock is held): diagnose in a worker process, show."""
        t0 = time.perf_counter()

        def progress(fraction: float, text: str) -> None:
            if self._stop.is_set():
                raise _CancelledError
            self.diag_bar.value = float(np.clip(100.0 * fraction, 0.0, 100.0))
            self.diag_status.content = f"diagnosis of **{path.name}**: {text} ({time.perf_counter() - t0:.0f} s)"

        try:
            from core.diagnosis.worker import diagnose_file

            # in a process of its own: in this one it would hold the interpreter lock for seconds
            report = Path(tempfile.mkdtemp(prefix="stribeck-report-"))
            doc = diagnose_file(path, progress=progress, cancelled=self._stop.is_set, report_dir=report)
            series = doc.pop("_series", None) or {}
            self._show_diagnosis(path.name, doc, series)
        except _CancelledError:
            return
        except StribeckError as exc:
            self.diag_status.content = f"diagnosis of **{path.name}** failed: {exc}"
            self._notify(client, "Refused", f"{path.name}: {exc}")
        except Exception as exc:  # a bug must not leave the lock held or the page silent
            log.exception("diagnosis of %s", path)
            self.diag_status.content = f"diagnosis of **{path.name}** failed: {type(exc).__name__}: {exc}"
            self._notify(client, "Diagnose", f"{path.name}: {type(exc).__name__}: {exc}")
        finally:
            self.diag_bar.animated = False
            self._diag_lock.release()

    def _show_diagnosis(self, name: str, doc: dict, series: dict) -> None:
        self._diag_doc = doc
        self.diag_apply.disabled = not self._diag_effects()
        g, cl = doc["gap"], doc.get("closed_loop")
        top = doc.get("top_effect") or "none (the residual is noise)"
        lines = [
            f"top effect: {top}" + (f" - found: {', '.join(doc['found'])}" if doc.get("found") else ""),
            "",
            f"| gap: {g.get('metric', '')} | |\n|---|---|",
            f"| datasheet model | {_fmt(g.get('datasheet'))} |",
            f"| re-identified (before) | {_fmt(g.get('before'))} |",
            f"| with the found effect(s) (after) | {_fmt(g.get('after'))} |",
            f"| unexplained (after / before) | {_fmt(g.get('unexplained'), '{:.3f}')} |",
        ]
        if cl:
            lines.append(
                f"| closed-loop velocity NRMSE | {_fmt(cl.get('nrmse_before'), '{:.3f}')} -> "
                f"{_fmt(cl.get('nrmse_after'), '{:.3f}')} |"
            )
        else:
            lines.append("| closed-loop velocity NRMSE | - (no protocol in the recording) |")
        self.diag_summary.content = "\n".join(lines)
        rows = [
            f"| {_md(x['name'])} | {_md(x.get('channel'))} | {_fmt(x.get('score'), '{:.3f}')} | "
            f"{_fmt(x.get('heldout_shrink'), '{:.3f}')} | {'**yes**' if x.get('significant') else 'no'} |"
            for x in doc.get("effects", [])
        ]
        self.diag_rank.content = (
            "**Ranking**\n\n| effect | channel | score | shrink | significant |\n|---|---|---|---|---|\n"
            + "\n".join(rows)
        )
        where = [
            f"| {_md(x.get('where'))} | {_md(x.get('kind'))} | {_fmt(x.get('share'), '{:.2f}')} | "
            + "#" * max(0, min(10, round(10 * float(x.get("share") or 0.0))))
            + " |"
            for x in doc.get("locations", [])
        ]
        self.diag_where.content = (
            "**Where the gap lies** (share of the re-identified model's residual)\n\n"
            "| where | kind | share | |\n|---|---|---|---|\n" + "\n".join(where)
            if where
            else ""
        )
        missing = doc.get("not_excited") or []
        self.diag_missing.content = (
            "**Not revealed by this recording**\n\n"
            + "\n".join(f"- {_md(x['name'])}: {_md(x['why'])}" for x in missing)
            if missing
            else "every catalogued effect is excited by this recording"
        )
        self._plot_diagnosis(series)
        self.diag_status.content = f"diagnosis of **{name}**: drawing the report figures"
        self._report_figures(doc, series)
        self.diag_bar.value = 100.0
        self.diag_status.content = (
            f"diagnosis of **{name}**: done in {doc.get('elapsed_s') or 0.0:.1f} s - top effect: {top}"
        )

    def _plot_diagnosis(self, series: dict) -> None:
        t, u = series.get("t"), series.get("u")
        if t is None or u is None or series.get("u_nominal") is None:
            self.diag_residual.visible = self.diag_loop.visible = False
            return
        moving = series.get("moving")
        idx = np.arange(len(t)) if moving is None else np.flatnonzero(moving)
        idx = idx[:: max(1, math.ceil(len(idx) / PLOT_POINTS))]  # standstill left out, as in the metric
        after = series.get("u_after", series["u_nominal"])
        self.diag_residual.data = (t[idx], u[idx] - series["u_nominal"][idx], u[idx] - after[idx])
        self.diag_residual.visible = True
        k = max(1, math.ceil(len(t) / PLOT_POINTS))
        sims = series.get("omega_sim_before"), series.get("omega_sim_after")
        if sims[0] is None or sims[1] is None or series.get("omega") is None:
            self.diag_loop.visible = False
            return
        n = min(len(t), len(sims[0]), len(sims[1]))
        self.diag_loop.data = tuple(np.asarray(a[:n:k], float) for a in (t, series["omega"], *sims))
        self.diag_loop.visible = True

    def _report_figures(self, doc: dict, series: dict) -> None:
        """The report writer's PNG figures, when it is there and works (the plots above stand
        in otherwise)."""
        for h in self._diag_images:
            h.remove()
        self._diag_images = []
        self.diag_figs.visible = False
        try:
            from matplotlib.image import imread

            index = Path(doc["report"])  # written by the worker process
            tmp = index.parent
            try:
                # in the report's order, with its captions; any PNG it wrote otherwise
                found = re.findall(r'<img src="([A-Za-z0-9_.-]+\.png)" alt="([^"]*)"', index.read_text("utf-8"))
                pngs = [(Path(tmp) / n, html.unescape(alt)) for n, alt in found if (Path(tmp) / n).is_file()]
                pngs = pngs or [(q, q.stem) for q in sorted(Path(tmp).rglob("*.png"))]
                images = [(label, imread(q)) for q, label in pngs[:8]]
            finally:
                shutil.rmtree(tmp, ignore_errors=True)
        except Exception as exc:  # not written yet, or failing: the uPlot figures stand
            log.info("report figures unavailable: %s", exc)
            return
        with self.diag_figs:
            for label, img in images:
                if img.dtype != np.uint8:
                    img = (np.clip(img, 0.0, 1.0) * 255).astype(np.uint8)
                img = img[..., :3] if img.ndim == 3 else np.stack([img] * 3, axis=-1)
                self._diag_images.append(self.server.gui.add_image(img, label=label, format="png"))
        self.diag_figs.visible = bool(self._diag_images)

    def _diag_effects(self) -> dict[str, dict]:
        """The found effects in the catalogue's parameter names: the closed-loop check's when
        it has them, else the fitted parameters the effect has (clipped to its limits)."""
        doc = self._diag_doc
        if not doc or not doc.get("found"):
            return {}
        cl = (doc.get("closed_loop") or {}).get("effects") or {}
        if cl:
            return {n: dict(p) for n, p in cl.items()}
        out = {}
        fitted = {x["name"]: x.get("params") or {} for x in doc.get("effects", [])}
        for name in doc["found"]:
            cls = CATALOGUE.get(name)
            if cls is None:
                continue
            names = {f.name for f in dataclasses.fields(cls)}
            kw = {}
            for k, v in fitted.get(name, {}).items():
                if k not in names or v is None:
                    continue
                if isinstance(v, float) and k in cls.LIMITS:
                    v = float(np.clip(v, *cls.LIMITS[k]))
                kw[k] = v
            try:
                out[name] = make_effect(name, **kw).params()
            except (StribeckError, TypeError, ValueError):
                continue
        return out

    def _on_apply_diagnosis(self, e) -> None:
        effects = self._diag_effects()
        if not effects:
            self._notify(e.client, "Refused", "no effect found to apply: run a diagnosis first")
            return
        if self._patch(e.client, rig={"fidelity": "standin", "effects": effects}) is not None:
            self._notify(e.client, "Diagnose", "rig: stand-in with " + ", ".join(effects), error=False)

    def _build_sets(self, gui) -> None:
        self.set_list = gui.add_dropdown(
            "Parameter set", tuple(s["name"] for s in self.sets.list()), initial_value="paper-sim"
        )
        self.set_name = gui.add_text("Save as", "my-set")
        save = gui.add_button("Save current")
        save.on_click(self._on_save_set)
        load = gui.add_button("Load")
        load.on_click(lambda e: self._load_set(e.client, self.set_list.value))
        compare = gui.add_button("Compare with current")
        compare.on_click(self._on_compare)
        self.set_diff = gui.add_markdown("")

    def _load_set(self, client, name: str) -> None:
        try:
            doc = self.sets.get(name)
        except (KeyError, DataError, ValidationError) as exc:
            if client is not None:
                client.add_notification("Sets", f"cannot load {name}: {exc}", color="red", auto_close_seconds=6.0)
            return
        self._patch(client, **doc)

    def _on_save_set(self, e) -> None:
        if not self._allowed(e.client):
            return
        try:
            self.sets.save(self.set_name.value, self.hub.state()["params"])
        except (DataError, ValidationError) as exc:
            if e.client is not None:
                e.client.add_notification("Sets", str(exc), color="red", auto_close_seconds=6.0)
            return
        self.set_list.options = tuple(s["name"] for s in self.sets.list())
        self.set_list.value = self.set_name.value

    def _on_compare(self, e) -> None:
        try:
            d = diff(self.hub.state()["params"], self.sets.get(self.set_list.value))
        except (KeyError, DataError, ValidationError) as exc:
            self.set_diff.content = f"cannot compare: {exc}"
            return
        rows = "\n".join(f"| {x['field']} | {x['current']} | {x['other']} |" for x in d)
        self.set_diff.content = (
            f"| field | current | {self.set_list.value} |\n|---|---|---|\n{rows}" if d else "no difference"
        )

    # --- sync: hub -> widgets (its own thread) ---------------------------------------------
    def _sync(self) -> None:
        period = 1.0 / SYNC_HZ
        while not self._stop.is_set():
            t0 = time.perf_counter()
            try:
                self._sync_once()
            except Exception:  # a widget update must never kill the sync thread
                log.exception("panel sync")
            self._stop.wait(max(0.0, period - (time.perf_counter() - t0)))

    def _sync_once(self) -> None:
        st = self.hub.state()
        if not st:
            return
        blocks, _ = self.hub.since(self._seq)
        for seq, tr in blocks:
            self._seq = seq
            self._env.add(tr["t"], tr.signals)
        st = {**st, "browsers": len(self.server.get_clients())}
        with self.server.atomic():
            self.display.content = self._display_html(st)
            self._sync_status(st)
            self._sync_params(st.get("params", {}))
            if blocks:
                self.plot_time.content = self._plot_time_html(self._env.t_end)
                for plot, names in (
                    (self.plot_w, ["omega", "omega_ref"]),
                    (self.plot_e, ["error"]),
                    (self.plot_u, ["u", "friction_hat"]),
                ):
                    x, *ys = self._env.line(names)
                    plot.data = (x - self._env.t_end, *ys)
            rms = st.get("cycle_rms_history_rps") or []
            if (len(rms), st.get("mode")) != self._rms_key:
                self._rms_key = (len(rms), st.get("mode"))
                if rms:
                    self.rms_plot.data = (np.arange(1, len(rms) + 1, dtype=float), np.asarray(rms, float))
            sig = st.get("signals", {})
            self._tick += 1
            if sig and self.animate.value and self._tick % SCENE_EVERY == 0:
                stuck = abs(sig.get("omega", 0.0)) < self.lt.rig.karnopp_band_rps
                self.scene.update(sig.get("x", 0.0), sig.get("theta", 0.0), stuck)

    @staticmethod
    def _status_html(st: dict, rig_text: str = "rig: nominal") -> str:
        if not st:
            return "<div style='font-size:13px'>waiting for the loop</div>"
        act = f" ({st['activity']})" if st.get("activity") else ""
        p = st.get("params") or {}
        return (
            "<div style='font-size:13px' data-display='status'>"
            f"mode <b data-display='status-mode'>{html.escape(st['mode'])}{act}</b>"
            f" &middot; running now: <b data-display='running-now'>{html.escape(str(st['controller']))}</b>"
            f" &middot; for Track: <b>{html.escape(str(p.get('controller', '-')))}</b>"
            f" &middot; speed x{html.escape(str(st['speed']))}"
            f"<br>{html.escape(rig_text)}</div>"
        )

    def _sync_status(self, st: dict) -> None:
        self.status.content = self._status_html(st, self._rig_text)
        trip = st.get("trip")
        self.trip_banner.content = (
            "<div data-display='trip' style='background:#c92a2a;color:white;padding:6px 8px;border-radius:4px;"
            f"font-size:13px'><b>TRIP: {html.escape(str(trip['reason']))}</b> at t = {trip['at_s']:.3f} s"
            f" - {html.escape(str(trip.get('detail') or ''))}. The rig is stopped (current 0).</div>"
            if trip
            else ""
        )
        self.trip_banner.visible = self.trip_ack.visible = bool(trip)
        ident = st.get("identification") or {}
        self.ident_bar.value = 100.0 * float(ident.get("progress", 0.0))
        tr = st.get("training") or {}
        if tr.get("state") == "running":
            self.train_bar.value = min(99.0, 5.0 * tr.get("epoch", 0))
            self.train_text.content = f"epoch {tr.get('epoch')} - SSE {tr.get('sse') or 0:.3e} A^2"
        elif tr.get("state") == "done":
            self.train_bar.value = 100.0
            self.train_text.content = (
                f"done: {tr['epochs']} epochs to within 1 % of the final SSE "
                f"{tr['final_sse']:.3e} A^2 ({tr['epoch']} run)"
            )
        self.trip_text.content = f"error: {st['error']}" if st.get("error") else ""
        caps = st.get("captures") or []
        if caps:
            self.cap_status.content = "\n".join(
                f"- #{c['id']} {c['label'] or ''}: **{c['state']}**"
                + (f" - {c['reason']}" if c["reason"] else "")
                + (f" - {c['recording']}" if c["recording"] else "")
                for c in caps[-5:]
            )
            done = {n for c in caps for n in c["recordings"]}
            if done - set(self.rec_list.options):
                self._refresh_recordings()
        ident_obj = self.hub.artifact("identification")
        key = (id(ident_obj), str(st.get("params", {}).get("network")))
        if key != self._curve_key:
            self._curve_key = key
            net = st.get("params", {}).get("network")
            if net:
                w = make_weights(net["W1"], net["W2"], net["mask"])
                pts = (ident_obj.omega_rps, ident_obj.current_A) if ident_obj is not None else (None, None)
                self.curve.data = friction_curve(w, *pts)

    def _put(self, key, handle, value) -> None:
        """Write ``value`` to ``handle`` only when the server's value changed since the last
        write: a value the user is typing, whose command has not reached the loop yet, is
        not overwritten with the old one."""
        if self._synced.get(key, _UNSET) != value:
            self._synced[key] = value
            handle.value = value

    def _sync_params(self, p: dict) -> None:
        if not p:
            return
        self._put("controller", self.controller, p["controller"])
        for ctrl, folder in self.gain_folders.items():
            folder.visible = ctrl == p["controller"] or p["controller"] == "open_loop"
        for (ctrl, g), inp in self.gain_inputs.items():
            inp.show(p["gains"][ctrl][g])
        net = p["network"]
        for (i, j), (on, val) in self.w1.items():
            self._put(("m", i, j), on, bool(net["mask"][i][j]))
            val.show(net["W1"][i][j])
        for i, val in enumerate(self.w2):
            val.show(net["W2"][i])
        self.u_ref.show(p["u_ref_A"])
        rig = p.get("rig") or {"fidelity": "nominal"}
        if self._synced.get("rig") != rig:
            self._synced["rig"] = rig
            names = [x.name for x in load_scenario(rig["scenario"])] if rig.get("scenario") else []
            names += [n for n in rig.get("effects") or {} if n not in names]
            self._rig_text = (
                f"rig: {rig['fidelity']}"
                + (f" ({rig['scenario']})" if rig.get("scenario") else "")
                + (" - effects: " + ", ".join(names) if names else "")
            )
            self.rig_text.content = self._rig_text

    @staticmethod
    def _display_html(st: dict) -> str:
        sig = st.get("signals", {})

        def f(v, fmt="{:.3f}"):
            return "-" if v is None else fmt.format(v)

        rows = [
            ("omega [rps]", f(sig.get("omega")), "omega_ref [rps]", f(sig.get("omega_ref"))),
            ("error [rps]", f(sig.get("error")), "u [A]", f(sig.get("u"), "{:.4f}")),
            ("x [m]", f(sig.get("x"), "{:.4f}"), "F_hat [A]", f(sig.get("friction_hat"), "{:.4f}")),
            ("RMS last cycle [rps]", f(st.get("cycle_rms_rps")), "mean RMS [rps]", f(st.get("mean_cycle_rms_rps"))),
            ("cycles", str(st.get("cycles", 0)), "t [s]", f(st.get("sim_time_s"), "{:.2f}")),
            (
                "real-time factor",
                f(st.get("realtime_factor"), "{:.2f}"),
                "lateness p99 [ms]",
                f(st.get("lateness_p99_ms"), "{:.2f}"),
            ),
            ("browsers", str(st.get("browsers", 0)), "mode", st.get("mode", "-")),
        ]
        ids = {
            "omega [rps]": "omega",
            "u [A]": "u",
            "RMS last cycle [rps]": "cycle-rms",
            "mean RMS [rps]": "mean-rms",
            "cycles": "cycles",
            "mode": "mode",
        }
        cells = "".join(
            f"<tr><td>{a}</td><td data-display='{ids.get(a, a)}' style='text-align:right;font-family:monospace'>{b}"
            f"</td><td>{c}</td><td data-display='{ids.get(c, c)}' style='text-align:right;font-family:monospace'>{d}"
            "</td></tr>"
            for a, b, c, d in rows
        )
        return f"<table style='width:100%;font-size:12px;border-collapse:collapse'>{cells}</table>"


def _fmt(v, fmt: str = "{:.3g}") -> str:
    return "-" if v is None else fmt.format(v)


def _md(v) -> str:
    """a value for a markdown table cell"""
    return "-" if v is None else str(v).replace("|", "\\|")


_AXES = (up.Axis(space=60, size=36), up.Axis(space=22, size=64))
"""x, y: more ticks than uPlot's default and a y gutter wide enough for '-12.5'"""


def _soft_range(half: float) -> dict:
    """uPlot's range config: pad the data by 10 %, and span at least [-half, half] (a flat
    signal gets a readable axis, not uPlot's 0-100)."""
    return {"min": {"pad": 0.1, "soft": -half, "mode": 2}, "max": {"pad": 0.1, "soft": half, "mode": 2}}


def _live_plot(gui, title: str, labels: list[str], colors: list[str], half: float):
    """A live plot: t - t_newest [s] in the fixed range [-WINDOW_S, 0] against one line per label."""
    z = np.array([-WINDOW_S, 0.0])
    series = (
        up.Series(label="t - now [s]"),
        *(up.Series(label=lb, stroke=c, width=1.5) for lb, c in zip(labels, colors, strict=True)),
    )
    scales = {
        "x": up.Scale(time=False, auto=False, range=(-WINDOW_S, 0.0)),
        "y": up.Scale(auto=True, range=_soft_range(half)),
    }
    return gui.add_uplot(
        (z, *[np.zeros(2) for _ in labels]), series, title=title, aspect=2.4, scales=scales, axes=_AXES
    )


def _plot(
    gui, title: str, labels: list[str], colors: list[str], aspect: float, width: float = 1.5, visible: bool = True
):
    """A time plot: t [s] against one line per label."""
    z = np.zeros(2)
    series = (
        up.Series(label="t [s]"),
        *(up.Series(label=lb, stroke=c, width=width) for lb, c in zip(labels, colors, strict=True)),
    )
    return gui.add_uplot((z, *[z for _ in labels]), series, title=title, aspect=aspect, scales=LIN, visible=visible)
