"""The Gains tab: one slider per gain of the chosen controller (typed values too; its track
grows for values beyond it), and the paper's presets."""

from __future__ import annotations

from core.control import GAIN_RANGES, GAIN_UNITS
from web.context import Ctx
from web.inputs import LiveInput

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
"""where each slider's track ends at first (it grows to hold a value beyond, up to the
server's range)"""


class GainsTab:
    def __init__(self, ctx: Ctx, gui) -> None:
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
                        hint=f"[{lo:g}, {hi:g}] {unit}; type a value beyond the track to grow it",
                        submit=lambda client, v, c=ctrl, g=g: ctx.patch_error(client, gains={c: {g: v}}),
                    )
        with gui.add_folder("Presets"):
            for name in ("paper-sim", "paper-exp"):
                gui.add_button(name).on_click(lambda e, n=name: ctx.load_set(e.client, n))
            gui.add_button("Reset to paper-sim").on_click(lambda e: ctx.load_set(e.client, "paper-sim"))

    def sync(self, st: dict) -> None:
        p = st.get("params")
        if not p:
            return
        for ctrl, folder in self.folders.items():
            folder.visible = ctrl == p["controller"] or p["controller"] == "open_loop"
        for (ctrl, g), inp in self.inputs.items():
            inp.show(p["gains"][ctrl][g])
