"""The control panel's header, above the tabs: what runs now and what Track will run, the
speed, the rig, and the numeric displays (STOP and a trip: :mod:`stribeck.web.safety`)."""

from __future__ import annotations

import html

from stribeck.core.standin.scenarios import load_scenario
from stribeck.server.state import LoopState
from stribeck.web.context import Ctx
from stribeck.web.inputs import Html


def rig_text(rig: dict | None) -> str:
    """'rig: standin (lab-rig) - effects: cogging, backlash'"""
    rig = rig or {"fidelity": "nominal"}
    names = [x.name for x in load_scenario(rig["scenario"])] if rig.get("scenario") else []
    names += [n for n in rig.get("effects") or {} if n not in names]
    return (
        f"rig: {rig['fidelity']}"
        + (f" ({rig['scenario']})" if rig.get("scenario") else "")
        + (" - effects: " + ", ".join(names) if names else "")
    )


def speed_text(speed: object) -> str:
    """'x1', 'x10', or 'max' (as fast as it goes: no factor)"""
    return "max" if str(speed) == "max" else f"x{speed}"


def status_html(st: LoopState | None, rig: str = "rig: nominal") -> str:
    if st is None:
        return "<div style='font-size:13px'>waiting for the loop</div>"
    act = f" ({st.activity})" if st.activity else ""
    p = st.params or {}
    return (
        "<div style='font-size:13px' data-display='status'>"
        f"mode <b data-display='status-mode'>{html.escape(st.mode)}{act}</b>"
        f" &middot; running now: <b data-display='running-now'>{html.escape(str(st.controller))}</b>"
        f" &middot; for Track: <b>{html.escape(str(p.get('controller', '-')))}</b>"
        f" &middot; speed <b data-display='speed'>{html.escape(speed_text(st.speed))}</b>"
        f"<br>{html.escape(rig)}</div>"
    )


def display_html(st: LoopState | None, browsers: int = 0) -> str:
    """The numeric displays; "-" for each value before the loop's first state."""
    sig = st.signals if st is not None else {}
    v = (lambda name: getattr(st, name)) if st is not None else (lambda name: None)

    def f(v, fmt="{:.3f}"):
        return "-" if v is None else fmt.format(v)

    rows = [
        ("omega [rps]", f(sig.get("omega")), "omega_ref [rps]", f(sig.get("omega_ref"))),
        ("error [rps]", f(sig.get("error")), "u [A]", f(sig.get("u"), "{:.4f}")),
        ("x [m]", f(sig.get("x"), "{:.4f}"), "F_hat [A]", f(sig.get("friction_hat"), "{:.4f}")),
        ("RMS last cycle [rps]", f(v("cycle_rms_rps")), "mean RMS [rps]", f(v("mean_cycle_rms_rps"))),
        ("cycles", str(v("cycles") or 0), "t [s]", f(v("sim_time_s"), "{:.2f}")),
        (
            "real-time factor",
            f(v("realtime_factor"), "{:.2f}"),
            "lateness p99 [ms]",
            f(v("lateness_p99_ms"), "{:.2f}"),
        ),
        ("browsers", str(browsers), "mode", v("mode") or "-"),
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


class Header:
    def __init__(self, ctx: Ctx, gui) -> None:
        gui.add_markdown("**stribeck** - simulated robot drive with friction")
        self.status = Html(gui, status_html(None))
        self.display = Html(gui, display_html(None))
        self.browsers = 0
        """pages open on the panel now (the panel sets it before each sync)"""
        self._rig_key: object = None
        self._rig = rig_text(None)

    def sync(self, st: LoopState) -> None:
        rig = (st.params or {}).get("rig")
        if rig != self._rig_key:
            self._rig_key, self._rig = rig, rig_text(rig)
        self.status.content = status_html(st, self._rig)
        self.display.content = display_html(st, self.browsers)
