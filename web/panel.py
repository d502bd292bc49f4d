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

import concurrent.futures as cf
import dataclasses
import hmac
import html
import logging
import math
import multiprocessing as mp
import re
import shutil
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import viser
import viser.uplot as up
from pydantic import ValidationError

from core.control import GAIN_RANGES, GAIN_UNITS
from core.errors import DataError, StribeckError
from core.experiments.identify import planned_duration_s
from core.names import CAPTURE_SIGNALS, CONTROLLERS, MODES, REFERENCES
from core.network.model import make_weights
from core.recording.view import csv_bytes
from core.recording.view import view as view_recordings
from core.standin import CATALOGUE, make_effect, parse_effect
from core.standin.scenarios import load_scenario, scenario_names
from server import commands as cm
from server.capture import RECORDING_NAME
from server.hub import Hub
from server.loop_thread import CommandError, LoopThread
from server.paramsets import ParamSets, diff
from web.inputs import Html, LiveInput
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
SIGNALS = list(CAPTURE_SIGNALS)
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
        self._ident_s = planned_duration_s(dt_s=lt.rig.dt_s)
        self._tick = 0
        self._pool: cf.ProcessPoolExecutor | None = None
        self._pool_lock = threading.Lock()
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
        with self._pool_lock:
            if self._pool is not None:
                self._pool.shutdown(wait=True, cancel_futures=True)
                self._pool = None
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
        self.display = Html(gui, self._display_html({}))
        tabs = gui.add_tab_group()
        with tabs.add_tab("Experiment"):
            self._build_experiment(gui)
        with tabs.add_tab("Gains"):
            self._build_gains(gui)
        with tabs.add_tab("Network"):
            self._build_network(gui)
        with tabs.add_tab("Trace"):
            with gui.add_folder("Capture"):
                self._build_capture(gui)
            with gui.add_folder("Recordings"):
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
        self.trip_banner = Html(gui, "", visible=False)
        self.trip_ack = gui.add_button("Acknowledge trip", color="red", visible=False)
        self.trip_ack.on_click(lambda e: self._send(e.client, cm.AckTripOp(op="ack_trip")))
        self.status = Html(gui, self._status_html({}))

    def _build_experiment(self, gui) -> None:
        self.mode_buttons = gui.add_button_group("Mode", ("Identify", "Train", "Track"))
        self.mode_buttons.on_click(lambda e: self._send(e.client, cm.ModeRequest(mode=e.target.value.lower())))
        self.stop_button = gui.add_button("STOP", color="red", icon=None)
        self.stop_button.on_click(lambda e: self._send(e.client, cm.StopOp(op="stop")))
        self.home_button = gui.add_button("Home")
        self.home_button.on_click(lambda e: self._send(e.client, cm.HomeOp(op="home")))
        self.controller = gui.add_dropdown(
            "Controller for Track",
            CONTROLLERS,
            initial_value="nfl",
            hint="the controller Track runs; the header shows the one running now",
        )
        self.controller.on_update(self._on_controller)
        self.ref_kind = gui.add_dropdown("Reference", REFERENCES, initial_value="paper")
        self.ref_amp = gui.add_number("Amplitude [rps]", 12.0, step=0.1, visible=False)
        self.ref_freq = gui.add_number("Frequency [rad/s]", 2.5, step=0.01, visible=False)
        self.ref_value = gui.add_number("Value [rps]", 1.0, step=0.1, visible=False)
        self.ref_at = gui.add_number("Step at [s]", 0.0, step=0.1, visible=False)
        self.ref_kind.on_update(lambda e: self._show_reference_fields())
        apply_ref = gui.add_button("Apply reference")
        apply_ref.on_click(self._on_reference)
        self.speed = gui.add_button_group("Speed", ("x1", "x10", "max"))
        self.speed.on_click(lambda e: self._patch(e.client, speed=e.target.value.lstrip("x")))
        gui.add_markdown(
            "x10 and max run the same fixed-step simulation as x1, only not paced to the wall clock: "
            "identification, training and tracking give the same results at every speed."
        )
        self.u_ref = LiveInput(
            gui,
            "Open-loop current [A]",
            lo=-cm.U_REF_LIMIT_A,
            hi=cm.U_REF_LIMIT_A,
            step=0.001,
            what="u_ref_A",
            submit=lambda client, v: self._patch_error(client, u_ref_A=v),
        )
        gui.add_markdown("**Identification** (constant-velocity sweeps)")
        self.ident_bar = gui.add_progress_bar(0.0)
        self.ident_text = Html(gui, "<div data-display='ident'>not run</div>")
        gui.add_markdown("**Training** (Levenberg-Marquardt)")
        self.train_bar = gui.add_progress_bar(0.0)
        self.train_text = Html(gui, "<div data-display='training'>not trained</div>")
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

    def _show_reference_fields(self) -> None:
        kind = self.ref_kind.value
        self.ref_amp.visible = self.ref_freq.visible = kind == "sine"
        self.ref_value.visible = kind in ("constant", "step")
        self.ref_at.visible = kind == "step"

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
                        decimals=10,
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
                    decimals=10,
                    submit=lambda client, v, i=i: self._weight_error(client, "W2", (i,), v),
                )
                self.w2.append(val)
        self.weights_html = Html(gui, "")
        self.curve = gui.add_uplot(
            (np.zeros(0), np.zeros(0), np.zeros(0)),
            (
                up.Series(label="omega [rps]"),
                up.Series(label="F_hat [A]", stroke="#1f77b4", width=2),
                up.Series(label="identification [A]", stroke="#000", width=0, points={"show": True, "size": 5}),
            ),
            title="friction curve F_hat(omega) (Fig. 5)",
            aspect=1.4,
            scales=LIN,
            axes=_AXES,
        )
        self._curve_key = None

    def _on_mask(self, e, i: int, j: int, handle) -> None:
        if e.client is None:  # the sync thread showing the server's mask
            return
        net = self._current("network")
        if net is None or bool(net["mask"][i][j]) == handle.value:
            return
        self._patch(e.client, network={"items": [{"which": "mask", "row": i, "col": j, "value": int(handle.value)}]})

    def _weight_error(self, client, which: str, idx: tuple, v: float) -> str | None:
        """One element, merged on the loop thread (never a whole matrix from a snapshot: two
        quick edits would lose one)."""
        item = {"which": which, "row": idx[0], "col": idx[1] if len(idx) > 1 else None, "value": v}
        return self._patch_error(client, network={"items": [item]})

    def _build_plots(self, gui) -> None:
        """The last WINDOW_S of the loop, on a time axis relative to the newest sample: the x
        range is fixed at [-WINDOW_S, 0], so nothing the browser keeps between updates (its
        zoom state, a tab hidden at zero width) can move the window off the data."""
        self.plot_time = Html(gui, self._plot_time_html(None))
        self.plot_w = _live_plot(gui, "velocity", ["omega [rps]", "omega_ref [rps]"], ["#d62728", "#333"], 1.0)
        self.plot_e = _live_plot(gui, "error omega_ref - omega", ["error [rps]"], ["#9467bd"], 0.05)
        self.plot_u = _live_plot(gui, "current", ["u [A]", "F_hat [A]"], ["#1f77b4", "#ff7f0e"], 0.05)
        self.rms_plot = gui.add_uplot(
            (np.zeros(0), np.zeros(0)),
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
        self.cap_sig = gui.add_dropdown("Level signal", tuple(SIGNALS), initial_value="omega", visible=False)
        self.cap_level = gui.add_number("Level", 0.0, step=0.01, visible=False)
        self.cap_edge = gui.add_dropdown("Edge", ("rising", "falling", "either"), initial_value="rising", visible=False)
        self.cap_mode = gui.add_dropdown("Mode to", MODES, initial_value="track", visible=False)
        self.cap_trig.on_update(lambda e: self._show_trigger_fields())
        self.cap_repeat = gui.add_number("Repeat", 1, min=1, max=1000, step=1)
        self.cap_label = gui.add_text("Label", "panel")
        arm = gui.add_button("Arm capture")
        arm.on_click(self._on_arm)
        self.cap_status = gui.add_markdown("no capture")

    def _show_trigger_fields(self) -> None:
        kind = self.cap_trig.value
        self.cap_sig.visible = self.cap_level.visible = self.cap_edge.visible = kind == "level"
        self.cap_mode.visible = kind == "mode"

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
        self.viewer_rms = Html(gui, "")

    def _recording_names(self) -> list[str]:
        if not self.recordings.is_dir():
            return []
        return sorted(
            (p.name for p in self.recordings.glob("*.mcap") if RECORDING_NAME.match(p.name) and not p.is_symlink()),
            reverse=True,
        )

    def _refresh_recordings(self, select: str | None = None) -> None:
        names = self._recording_names() or ["(none)"]
        self.rec_list.options = tuple(names)
        self.rec_list.value = self.rec_list.value if self.rec_list.value in names else names[0]
        # the overlay stays "(none)" until the user picks a second recording
        self.rec_other.options = ("(none)", *[n for n in names if n != "(none)"])
        if self.rec_other.value not in self.rec_other.options:
            self.rec_other.value = "(none)"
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
            data = self._offload(csv_bytes, path)
        except DataError as exc:
            client.add_notification("Recordings", str(exc), color="red", auto_close_seconds=6.0)
            return
        client.send_file_download(path.name[:-5] + ".csv", data, save_immediately=True)

    def _offload(self, fn, *args):
        """Run ``fn`` in the panel's worker process: reading and converting a recording is
        seconds of Python that would otherwise take the interpreter from the loop thread."""
        with self._pool_lock:
            if self._pool is None:
                self._pool = cf.ProcessPoolExecutor(max_workers=1, mp_context=mp.get_context("spawn"))
            pool = self._pool
        try:
            return pool.submit(fn, *args).result(120)
        except cf.process.BrokenProcessPool:
            with self._pool_lock:
                self._pool = None
            raise DataError("the panel's worker process died; try again") from None

    def _on_delete(self, e) -> None:
        path = self._selected(e.client, self.rec_list.value)
        if path is not None and self._allowed(e.client):
            path.unlink()
            self._refresh_recordings()

    def _on_view(self, e) -> None:
        paths = []
        for n in dict.fromkeys([self.rec_list.value, self.rec_other.value]):  # the same one once
            if n == "(none)":
                continue
            path = self._selected(e.client, n)
            if path is None:
                return
            paths.append(path)
        if not paths:
            return
        try:
            v = self._offload(view_recordings, paths)
        except DataError as exc:
            self._notify(e.client, "Viewer", str(exc))
            return
        series = list(v["series"])
        while len(series) < 2:
            series.append(np.full(v["t"].size, np.nan))
        _set_data(self.viewer, (v["t"], *series[:2]))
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
        self.viewer_rms.content = _table_html(
            ("recording", "signal", "aligned", "cycles", "RMS per cycle [rps]"), rows, numeric=(3,)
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
        self.diag_summary = Html(gui, "")
        self.diag_apply = gui.add_button("Apply found effect to the simulated rig", disabled=True)
        self.diag_apply.on_click(self._on_apply_diagnosis)
        self.diag_rank = Html(gui, "")
        self.diag_where = Html(gui, "")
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
            self._show_diagnosis(path.name, doc, series, t0)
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

    def _show_diagnosis(self, name: str, doc: dict, series: dict, t0: float) -> None:
        self._diag_doc = doc
        self.diag_apply.disabled = not self._diag_effects()
        g, cl = doc["gap"], doc.get("closed_loop")
        top = doc.get("top_effect") or "none (the residual is noise)"
        rows = [
            ("datasheet model", _num(g.get("datasheet"))),
            ("re-identified (before)", _num(g.get("before"))),
            ("with the found effect(s) (after)", _num(g.get("after"))),
            ("unexplained (after / before)", _num(g.get("unexplained"))),
            (
                "closed-loop velocity NRMSE",
                f"{_num(cl.get('nrmse_before'))} -> {_num(cl.get('nrmse_after'))}"
                if cl
                else "- (no protocol in the recording)",
            ),
        ]
        note = ""
        if (g.get("before") or 0) > (g.get("datasheet") or math.inf):
            note = (
                "<p style='font-size:12px'>The re-identified model does worse than the datasheet on the held-out "
                "samples: it was fitted on the other segments, and what it learnt there does not carry over. "
                "The friction differs between segments (with position, time or direction): an effect the "
                "nominal model lacks, not a wrong datasheet.</p>"
            )
        head = f"top effect: {html.escape(top)}" + (
            f" - found: {html.escape(', '.join(doc['found']))}" if doc.get("found") else ""
        )
        self.diag_summary.content = (
            f"<p><b>{head}</b></p>" + _table_html(("gap: " + g.get("metric", ""), "value"), rows, numeric=(1,)) + note
        )
        ranking = [
            (
                x["name"],
                x.get("channel") or "-",
                _num(x.get("score")),
                _num(x.get("heldout_shrink"), floor=-10.0),
                "yes" if x.get("significant") else "no",
            )
            for x in doc.get("effects", [])
        ]
        self.diag_rank.content = "<p><b>Ranking</b> (shrink: share of the held-out gap the effect closes)</p>" + (
            _table_html(("effect", "channel", "score", "shrink", "significant"), ranking, numeric=(2, 3))
        )
        where = [
            (
                x.get("where") or "-",
                x.get("kind") or "-",
                _num(x.get("share")),
                "#" * max(0, min(10, round(10 * float(x.get("share") or 0.0)))),
            )
            for x in doc.get("locations", [])
        ]
        self.diag_where.content = (
            "<p><b>Where the gap lies</b> (share of the re-identified model's residual)</p>"
            + _table_html(("where", "kind", "share", ""), where, numeric=(2,))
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
            f"diagnosis of **{name}**: done in {time.perf_counter() - t0:.1f} s from the click "
            f"(the diagnosis itself {doc.get('elapsed_s') or 0.0:.1f} s; the rest starts its process)"
            f" - top effect: {top}"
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
        _set_data(self.diag_residual, (t[idx], u[idx] - series["u_nominal"][idx], u[idx] - after[idx]))
        self.diag_residual.visible = True
        k = max(1, math.ceil(len(t) / PLOT_POINTS))
        sims = series.get("omega_sim_before"), series.get("omega_sim_after")
        if sims[0] is None or sims[1] is None or series.get("omega") is None:
            self.diag_loop.visible = False
            return
        n = min(len(t), len(sims[0]), len(sims[1]))
        _set_data(self.diag_loop, tuple(np.asarray(a[:n:k], float) for a in (t, series["omega"], *sims)))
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
        self.ident_text.content = f"<div data-display='ident'>{html.escape(_ident_text(st, self._ident_s))}</div>"
        tr = st.get("training") or {}
        if tr.get("state") == "running":
            self.train_bar.value = min(99.0, 5.0 * tr.get("epoch", 0))
        elif tr.get("state") == "done":
            self.train_bar.value = 100.0
        self.train_text.content = f"<div data-display='training'>{html.escape(_training_text(st))}</div>"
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
                _set_data(self.curve, friction_curve(w, *pts))
                self.weights_html.content = _weights_html(net)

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


def make_panel(lt: LoopThread, hub: Hub, cfg) -> Panel:
    """The panel for a server of ``cfg`` (a ``server.app.ServeConfig``)."""
    return Panel(
        lt,
        hub,
        host=cfg.host,
        port=cfg.panel_port,
        token=cfg.token,
        recordings=cfg.recordings,
        paramsets=cfg.paramsets,
    )


def _duration(s: float) -> str:
    s = max(0.0, s)
    return f"{s:.0f} s" if s < 90 else f"{s // 60:.0f} min {s % 60:02.0f} s"


def _ident_text(st: dict, planned_s: float) -> str:
    """Where the identification stands: percentage and wall time left, or its result."""
    ident = st.get("identification") or {}
    if st.get("mode") == "identify":
        p = float(ident.get("progress", 0.0))
        rtf = float(st.get("realtime_factor") or 0.0)
        left = f"about {_duration((1.0 - p) * planned_s / rtf)} left" if rtf > 0 and p > 0 else "starting"
        return f"{100 * p:.0f} % of {planned_s:.0f} s simulated - {left} at x{st.get('speed')}"
    if ident.get("pairs"):
        return f"done: {ident['pairs']} velocity-current pairs (Train uses them)"
    return "not run: Identify sweeps constant velocities and measures the current each needs"


def _training_text(st: dict) -> str:
    tr = st.get("training") or {}
    state = tr.get("state")
    if state == "running":
        return f"epoch {tr.get('epoch')}: sum of squared errors {tr.get('sse') or 0:.3g} A^2"
    if state == "done":
        net = (st.get("params") or {}).get("network") or {}
        in_use = net.get("W1") == tr.get("W1") and net.get("W2") == tr.get("W2")
        return (
            f"done after {tr['epoch']} epochs: sum of squared errors {tr['final_sse']:.3g} A^2 "
            f"(within 1 % of that after {tr['epochs']}). "
            + (
                "The trained weights are in use."
                if in_use
                else "The trained weights are not in use until you press Apply trained weights."
            )
        )
    if state in ("failed", "cancelled"):
        return f"training {state}" + (f": {tr['error']}" if tr.get("error") else "")
    return "not trained: Train fits the network to the identification's pairs"


def _table_html(head: tuple[str, ...], rows: list[tuple], numeric: tuple[int, ...] = ()) -> str:
    """A small table with its columns apart and numbers right-aligned."""

    def cell(i, v, tag="td"):
        align = "right" if i in numeric else "left"
        return f"<{tag} style='text-align:{align};padding:1px 6px;vertical-align:top'>{html.escape(str(v))}</{tag}>"

    h = "".join(cell(i, v, "th") for i, v in enumerate(head))
    body = "".join("<tr>" + "".join(cell(i, v) for i, v in enumerate(r)) + "</tr>" for r in rows)
    return f"<table style='font-size:12px;border-collapse:collapse'><tr>{h}</tr>{body}</table>"


def _num(v, floor: float | None = None) -> str:
    """A number for reading: 3 significant digits, '< floor' below a bound."""
    if v is None:
        return "-"
    if floor is not None and v < floor:
        return f"< {floor:g}"
    return f"{v:.3g}"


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
    return gui.add_uplot(
        (z, *[z for _ in labels]), series, title=title, aspect=aspect, scales=LIN, axes=_AXES, visible=visible
    )


def _set_data(plot, data: tuple[np.ndarray, ...]) -> None:
    """Data with gaps (NaN) and a y axis fitted to its finite values. uPlot takes NaN for a
    number: its own auto range over a series with a gap comes out NaN and nothing is drawn;
    the canvas skips the NaN points of a fixed range."""
    ys = np.concatenate([np.asarray(a, float).ravel() for a in data[1:]]) if len(data) > 1 else np.zeros(0)
    ys = ys[np.isfinite(ys)]
    lo, hi = (float(ys.min()), float(ys.max())) if ys.size else (-1.0, 1.0)
    pad = 0.08 * (hi - lo) if hi > lo else max(abs(hi), 1e-3) * 0.5
    plot.scales = {"x": up.Scale(time=False, auto=True), "y": up.Scale(auto=False, range=(lo - pad, hi + pad))}
    plot.data = data


def _weights_html(net: dict) -> str:
    """The network's weights to 4 significant digits, pruned ones marked."""
    names = ("Stribeck", "viscous", "sign")
    rows = "".join(
        f"<tr><td>{n}</td>"
        + "".join(
            f"<td style='text-align:right'>{net['W1'][i][j]:.4g}{'' if net['mask'][i][j] else ' (pruned)'}</td>"
            for j in range(2)
        )
        + f"<td style='text-align:right'>{net['W2'][i]:.4g}</td></tr>"
        for i, n in enumerate(names)
    )
    head = "<tr><th></th><th>W1 w_k [1/rps]</th><th>W1 w_k-1 [1/rps]</th><th>W2 [A]</th></tr>"
    return f"<table style='font-size:12px;border-spacing:8px 2px' data-display='weights'>{head}{rows}</table>"
