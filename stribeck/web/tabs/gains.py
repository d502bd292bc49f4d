"""The Gains tab: one slider per gain of the chosen controller (typed values too; its track
grows for values beyond it), the paper's presets, and nfl_adaptive's adaptation (switch,
forgetting factor, dead band, bounds of the weights, reset, the weights as adapted now)."""

from __future__ import annotations

import html

from stribeck.core.control import GAIN_RANGES, GAIN_UNITS
from stribeck.core.params import W2_LIMIT_A
from stribeck.server import commands as cm
from stribeck.server.state import LoopState
from stribeck.web.context import Ctx
from stribeck.web.inputs import Html
from stribeck.web.liveinput import LiveInput

GAIN_STEPS = {
    "kp": 1e-4,
    "ki": 1e-3,
    "kd": 1e-4,
    "n": 1.0,
    "kv": 1.0,
    "sigma0": 0.1,
    "sigma1": 1e-4,
    "F_C": 1e-4,
    "F_S": 1e-4,
    "omega_s": 1e-3,
    "F_v": 1e-5,
}
SLIDER_MAX = {
    ("pid", "kp"): 0.1,
    ("pid", "ki"): 1.0,
    ("pid", "kd"): 0.05,
    ("pid", "n"): 1000.0,
    ("pi", "kp"): 1.0,
    ("pi", "ki"): 50.0,
    ("nfl", "kp"): 5000.0,
    ("nfl", "kv"): 2000.0,
    ("nfl_adaptive", "kp"): 5000.0,
    ("nfl_adaptive", "kv"): 2000.0,
    ("lugre", "kp"): 5000.0,
    ("lugre", "kv"): 2000.0,
    ("lugre", "sigma0"): 200.0,
    ("lugre", "sigma1"): 0.5,
    ("lugre", "F_C"): 0.5,
    ("lugre", "F_S"): 0.5,
    ("lugre", "omega_s"): 2.0,
    ("lugre", "F_v"): 0.01,
}
"""where each slider's track ends at first (it grows to hold a value beyond, up to the
server's range)"""
NEURONS = ("Stribeck", "viscous", "sign")


def adapted_html(st: LoopState | None) -> str:
    """nfl_adaptive's output weights as adapted now, and how many updates made them."""
    a = st.adaptation if st is not None else None
    p = (st.params if st is not None else {}).get("adaptation") or {}
    if a is None:
        w, what = p.get("W2_A"), "(nfl_adaptive goes on from these)"
    else:
        w, what = a["W2_A"], f"after {a['updates']} updates"
    cells = "".join(f"<td style='text-align:right'>{v:.5g}</td>" for v in (w or ()))
    return (
        "<div data-display='adapted-w2'><table><tr><th>W2 [A]</th>"
        + "".join(f"<th>{n}</th>" for n in NEURONS)
        + f"</tr><tr><td>adapted</td>{cells}</tr></table>{html.escape(what)}</div>"
    )


STATIC_CURVE_FROM = {"identification": "from the identification", "gains": "as these gains had it"}


def presliding_html(st: LoopState | None) -> str:
    """The last presliding test: what it found and whether it went into the gains."""
    if st is None:
        return "No presliding test yet."
    if st.activity == "presliding":
        return "Presliding test running..."
    pre = st.presliding
    if not pre:
        return "No presliding test yet."
    text = html.escape(pre["message"])
    if pre["presliding"]:
        text += (
            f"<br>sigma0 {pre['sigma0_A_per_rev']:.4g} A/rev, sigma1 {pre['sigma1_A_per_rps']:.4g} A/rps; "
            f"static curve {STATIC_CURVE_FROM.get(pre['static_curve'], '?')}; "
            + ("set in the gains above" if pre["applied"] else "not set")
        )
    return text


class GainsTab:
    def __init__(self, ctx: Ctx, gui) -> None:
        self.ctx = ctx
        self.inputs: dict[tuple[str, str], LiveInput] = {}
        self.folders = {}
        for ctrl in GAIN_RANGES:
            with gui.add_folder(f"{ctrl.upper()} gains") as folder:
                self.folders[ctrl] = folder
                for g, (lo, hi) in GAIN_RANGES[ctrl].items():
                    unit = GAIN_UNITS[ctrl][g]
                    self.inputs[ctrl, g] = LiveInput(
                        gui,
                        f"{g} [{unit}]",
                        lo=lo,
                        hi=hi,
                        step=GAIN_STEPS[g],
                        span=(lo, SLIDER_MAX[ctrl, g]),
                        what=f"{ctrl} {g}",
                        hint=f"the server takes {lo:g} to {hi:g} {unit}; the track grows to hold a value beyond it",
                        submit=lambda client, v, c=ctrl, g=g: ctx.patch_error(client, gains={c: {g: v}}),
                    )
        with self.folders["lugre"]:
            gui.add_button(
                "Identify bristles (presliding test)",
                hint="a 0.5 s current sine at 0.2 F_S and 20 Hz, open loop, from rest: sigma0 and sigma1 from it, "
                "the static curve from the identification (or these gains), kp and kv kept",
            ).on_click(lambda e: ctx.send(e.client, cm.PreslidingOp(op="presliding")))
            self.presliding = Html(gui, presliding_html(None))
        with gui.add_folder("Adaptation (nfl_adaptive)") as self.adapt_folder:
            self.adapt_on = gui.add_checkbox("Adapt", True, hint="RLS on the output weights while tracking")
            self.adapt_on.on_update(self._on_switch)
            self.adapt: dict[str, LiveInput] = {
                "forgetting": LiveInput(
                    gui,
                    "forgetting lambda [-]",
                    lo=1e-6,
                    hi=1.0,
                    step=1e-5,
                    what="forgetting",
                    hint="0 < lambda <= 1; memory about 1e-4 s / (1 - lambda)",
                    submit=lambda client, v: ctx.patch_error(client, adaptation={"forgetting": v}),
                ),
                "deadband_rps": LiveInput(
                    gui,
                    "dead band [rps]",
                    lo=0.0,
                    hi=10.0,
                    step=0.01,
                    what="deadband_rps",
                    hint="no adaptation while |omega| is below this",
                    submit=lambda client, v: ctx.patch_error(client, adaptation={"deadband_rps": v}),
                ),
            }
            for side in ("min", "max"):
                for i, n in enumerate(NEURONS):
                    self.adapt[f"W2_{side}_A", i] = LiveInput(
                        gui,
                        f"W2 {side} {n} [A]",
                        lo=-W2_LIMIT_A,
                        hi=W2_LIMIT_A,
                        step=1e-3,
                        what=f"W2_{side}_A[{i}]",
                        submit=lambda client, v, k=f"W2_{side}_A", i=i: self._send_bound(client, k, i, v),
                    )
            gui.add_button("Reset adaptation").on_click(
                lambda e: ctx.send(e.client, cm.ResetAdaptationOp(op="reset_adaptation"))
            )
            self.adapted = Html(gui, adapted_html(None))
        with gui.add_folder("Presets"):
            for name in ("paper-sim", "paper-exp"):
                gui.add_button(f"{name} gains", hint=f"every controller's gains of {name}; the weights stay").on_click(
                    lambda e, n=name: ctx.load_set(e.client, n, part="gains")
                )
            gui.add_button(
                "Paper's network weights", hint="W1 and W2 as the paper gives them (Network tab); the gains stay"
            ).on_click(lambda e: ctx.load_set(e.client, "paper-sim", part="network"))
        self._switch_shown: bool | None = None
        self._adapted_shown = ""
        self._presliding_shown = presliding_html(None)

    def _on_switch(self, e) -> None:
        if e.client is None:  # the sync thread showing the server's switch
            return
        if e.target.value != self.ctx.current("adaptation.enabled"):
            self.ctx.patch(e.client, adaptation={"enabled": e.target.value})

    def _send_bound(self, client, key: str, i: int, v: float) -> str | None:
        """One bound, the other two as the server has them."""
        now = list(self.ctx.current(f"adaptation.{key}") or ())
        if len(now) != 3:
            return "the server's bounds are not known yet"
        now[i] = v
        return self.ctx.patch_error(client, adaptation={key: now})

    def sync(self, st: LoopState) -> None:
        p = st.params
        if not p:
            return
        for ctrl, folder in self.folders.items():
            shown = "nfl" if p["controller"] == "nfl_informed" else p["controller"]  # the NFL's gains
            folder.visible = ctrl == shown or shown == "open_loop"
        for (ctrl, g), inp in self.inputs.items():
            inp.show(p["gains"][ctrl][g])
        a = p.get("adaptation")
        self.adapt_folder.visible = p["controller"] == "nfl_adaptive"
        if a:
            if self._switch_shown != a["enabled"]:
                self._switch_shown = a["enabled"]
                self.adapt_on.value = a["enabled"]
            for key, inp in self.adapt.items():
                inp.show(a[key[0]][key[1]] if isinstance(key, tuple) else a[key])
        text = adapted_html(st)
        if text != self._adapted_shown:  # only what changed goes to the browsers
            self._adapted_shown = text
            self.adapted.content = text
        text = presliding_html(st)
        if text != self._presliding_shown:
            self._presliding_shown = text
            self.presliding.content = text
