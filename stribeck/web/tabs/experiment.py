"""The Experiment tab: modes and Home (STOP is in the safety panel, seen from every tab), the
controller for Track, the reference, the speed, the open-loop current, identification and
training in words, the rig, access."""

from __future__ import annotations

import hmac
import html

from stribeck.core.errors import StribeckError
from stribeck.core.experiments.identify import planned_duration_s
from stribeck.core.names import CONTROLLERS, REFERENCES
from stribeck.core.standin import parse_effect
from stribeck.core.standin.scenarios import scenario_names
from stribeck.server import commands as cm
from stribeck.server.state import LoopState
from stribeck.web.context import Ctx
from stribeck.web.header import rig_text
from stribeck.web.inputs import Html, NumberField
from stribeck.web.liveinput import LiveInput
from stribeck.web.text import duration


def ident_text(st: LoopState, planned_s: float) -> str:
    """Where the identification stands: percentage and wall time left, or its result."""
    ident = st.identification or {}
    if st.mode == "identify":
        p = float(ident.get("progress", 0.0))
        rtf = float(st.realtime_factor or 0.0)
        left = f"about {duration((1.0 - p) * planned_s / rtf)} left" if rtf > 0 and p > 0 else "starting"
        return f"{100 * p:.0f} % of {planned_s:.0f} s simulated - {left} at x{st.speed}"
    if ident.get("pairs"):
        return f"done: {ident['pairs']} velocity-current pairs (Train uses them)"
    return "not run: Identify sweeps constant velocities and measures the current each needs"


def training_text(st: LoopState) -> str:
    tr = st.training or {}
    state = tr.get("state")
    if state == "running":
        return f"epoch {tr.get('epoch')}: sum of squared errors {tr.get('sse') or 0:.3g} A^2"
    if state == "done":
        net = (st.params or {}).get("network") or {}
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


def open_loop_note(mode: str | None, running: str | None) -> str:
    """Where the open-loop current is not in use now: what it needs."""
    if mode == "track" and running == "open_loop":
        return ""
    return (
        "<div style='color:#666;font-size:12px;margin-top:-4px' data-display='u-ref-needs'>"
        "drives the rig in Track with the controller open_loop"
        f" (now: {html.escape(str(mode))}, {html.escape(str(running))})</div>"
    )


class ExperimentTab:
    def __init__(self, ctx: Ctx, gui, animate: bool = True) -> None:
        self.ctx = ctx
        self._planned_s = planned_duration_s(dt_s=ctx.dt_s)
        mode = gui.add_button_group("Mode", ("Identify", "Train", "Track"))
        mode.on_click(lambda e: ctx.send(e.client, cm.ModeRequest(mode=e.target.value.lower())))
        gui.add_button("Home").on_click(lambda e: ctx.send(e.client, cm.HomeOp(op="home")))
        self.controller = gui.add_dropdown(
            "Controller for Track",
            CONTROLLERS,
            initial_value="nfl",
            hint="the controller Track runs; the header shows the one running now",
        )
        self.controller.on_update(self._on_controller)
        self.ref_kind = gui.add_dropdown("Reference", REFERENCES, initial_value="paper")
        self.ref_amp = NumberField(gui, "Amplitude [rps]", 12.0, visible=False)
        self.ref_freq = NumberField(gui, "Frequency [rad/s]", 2.5, visible=False)
        self.ref_value = NumberField(gui, "Value [rps]", 1.0, visible=False)
        self.ref_at = NumberField(gui, "Step at [s]", 0.0, lo=0.0, visible=False)
        self.ref_kind.on_update(lambda e: self._show_reference_fields())
        gui.add_button("Apply reference").on_click(self._on_reference)
        speed = gui.add_button_group("Speed", ("x1", "x10", "max"))
        speed.on_click(lambda e: ctx.patch(e.client, speed=e.target.value.lstrip("x")))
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
            submit=lambda client, v: ctx.patch_error(client, u_ref_A=v),
        )
        self.u_ref_needs = Html(gui, "")
        gui.add_markdown("**Identification** (constant-velocity sweeps)")
        self.ident_bar = gui.add_progress_bar(0.0)
        self.ident_text = Html(gui, "<div data-display='ident'>not run</div>")
        gui.add_markdown("**Training** (Levenberg-Marquardt)")
        self.train_bar = gui.add_progress_bar(0.0)
        self.train_text = Html(gui, "<div data-display='training'>not trained</div>")
        apply_trained = gui.add_button("Apply trained weights")
        apply_trained.on_click(lambda e: ctx.send(e.client, cm.ApplyTrainingOp(op="apply_training")))
        self.error_text = gui.add_markdown("")
        with gui.add_folder("Rig", expand_by_default=False):
            self.rig_choice = gui.add_dropdown("Rig", ("nominal", *scenario_names()), initial_value="nominal")
            self.rig_effects = gui.add_text("Effects", "")
            gui.add_markdown(
                "effects: `NAME[:key=value,...]` separated by `;`, e.g. `cogging:amplitude_A=0.02; backlash`"
            )
            gui.add_button("Apply rig").on_click(self._on_rig)
            self.rig_text = gui.add_markdown("rig: nominal")
        self.animate = gui.add_checkbox(
            "Animate 3-D view",
            animate,
            hint="every move re-renders the scene in every browser; pause it on a machine without a GPU",
        )
        if ctx.token:
            with gui.add_folder("Access"):
                tok = gui.add_text("Token", "")
                tok.on_update(lambda e: self._on_token(e, tok))
        self._shown: dict = {}

    def _on_rig(self, e) -> None:
        """The stand-in of the chosen scenario plus the typed effects (none: the nominal rig)."""
        try:
            effects = {x.name: x.params() for x in map(parse_effect, filter(None, self.rig_effects.value.split(";")))}
        except StribeckError as exc:
            self.ctx.notify(e.client, "Refused", str(exc))
            return
        choice = self.rig_choice.value
        doc: dict = {"fidelity": "nominal" if choice == "nominal" and not effects else "standin"}
        if choice != "nominal":
            doc["scenario"] = choice
        if effects:
            doc["effects"] = effects
        self.ctx.patch(e.client, rig=doc)

    def _on_token(self, e, handle) -> None:
        if e.client is None:
            return
        if hmac.compare_digest(handle.value.encode(), (self.ctx.token or "").encode()):
            self.ctx.authorized.add(e.client.client_id)
            self.ctx.notify(e.client, "Access", "Token accepted: this page may change the experiment.", error=False)

    def _on_controller(self, e) -> None:
        if e.client is None:  # the sync thread showing the server's choice
            return
        if e.target.value != self.ctx.current("controller"):
            self.ctx.patch(e.client, controller=e.target.value)

    def _show_reference_fields(self) -> None:
        kind = self.ref_kind.value
        self.ref_amp.visible = self.ref_freq.visible = kind == "sine"
        self.ref_value.visible = kind in ("constant", "step")
        self.ref_at.visible = kind == "step"

    def _on_reference(self, e) -> None:
        kind = self.ref_kind.value
        doc = {"kind": kind}
        try:
            if kind == "sine":
                doc |= {"amplitude_rps": self.ref_amp.typed(), "frequency_rad_s": self.ref_freq.typed()}
            elif kind == "constant":
                doc |= {"value_rps": self.ref_value.typed()}
            elif kind == "step":
                doc |= {"value_rps": self.ref_value.typed(), "at_s": self.ref_at.typed()}
        except ValueError as exc:
            self.ctx.notify(e.client, "Refused", str(exc))
            return
        self.ctx.patch(e.client, reference=doc)

    def _show(self, key, handle, value) -> None:
        """Write ``value`` only when the server's value changed since the last write."""
        if self._shown.get(key, self) != value:
            self._shown[key] = value
            handle.value = value

    def sync(self, st: LoopState) -> None:
        p = st.params or {}
        if p:
            self._show("controller", self.controller, p["controller"])
            self.u_ref.show(p["u_ref_A"])
            note = open_loop_note(st.mode, st.controller)
            if self._shown.get("u_ref_needs") != note:
                self._shown["u_ref_needs"] = note
                self.u_ref_needs.content = note
            rig = p.get("rig")
            if self._shown.get("rig", self) != rig:
                self._shown["rig"] = rig
                self.rig_text.content = rig_text(rig)
        ident = st.identification or {}
        self.ident_bar.value = 100.0 * float(ident.get("progress", 0.0))
        self.ident_text.content = f"<div data-display='ident'>{html.escape(ident_text(st, self._planned_s))}</div>"
        tr = st.training or {}
        if tr.get("state") == "running":
            self.train_bar.value = min(99.0, 5.0 * tr.get("epoch", 0))
        elif tr.get("state") == "done":
            self.train_bar.value = 100.0
        self.train_text.content = f"<div data-display='training'>{html.escape(training_text(st))}</div>"
        self.error_text.content = f"error: {st.error}" if st.error else ""
