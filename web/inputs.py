"""Inputs that change the live rig: the page never sends a value the user did not enter.

- A write from Python (the sync thread showing the server's value, or a refusal putting it
  back) fires viser's callback with ``client=None``; such events are not the user's and
  are never sent.
- A value reaches the rig once the input has been still for ``QUIET_S`` (a debounce): a
  drag sends the value it rests on, typing ``0.05`` never runs 0 on the way, and at most
  1/QUIET_S values a second leave the page, always including the last.
- A slider whose track is shorter than the server's range grows its track to hold a typed
  value (or a value set over the API); it never clamps and writes back. The browser's own
  number box clamps on blur to the track it last knew: a value equal to that old bound
  arriving just after a value beyond it is the browser's clamp, not the user's, and is
  dropped.
- A refused value shows a red line under the input (viser's notifications are global and
  far from the field) until the next accepted value, and the input shows the server's value
  again (written by the sync thread, as every value that shows server state).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable

QUIET_S = 0.25
"""an input's value is sent once it has not changed for this long [s]"""
CLAMP_ECHO_S = 1.5
"""after a value beyond its track, the track's old bounds from the browser are its clamp [s]"""

Submit = Callable[[object, float], str | None]
"""(client, value) -> None when applied, else the reason it was refused"""


def nice_ceil(v: float, limit: float) -> float:
    """The smallest 1-2-5 number >= v (at most ``limit``): a grown slider's new end."""
    if v <= 0:
        return min(limit, 1.0)
    e = math.floor(math.log10(v))
    for m in (1, 2, 5, 10):
        c = m * 10.0**e
        if c >= v * (1 - 1e-12):
            return min(limit, float(f"{c:.12g}"))
    return limit


def fmt_value(v: float) -> str:
    return f"{v:.6g}"


class Html:
    """viser's HTML element with the side padding and font size of its markdown, so tables
    and lines line up with the rest of the panel."""

    STYLE = "padding:0 0.65em;font-size:13px"

    def __init__(self, gui, content: str = "", visible: bool = True) -> None:
        self._h = gui.add_html(self._wrap(content), visible=visible)

    def _wrap(self, content: str) -> str:
        return f"<div style='{self.STYLE}'>{content}</div>" if content else ""

    @property
    def content(self) -> str:
        return self._h.content

    @content.setter
    def content(self, value: str) -> None:
        self._h.content = self._wrap(value)

    @property
    def visible(self) -> bool:
        return self._h.visible

    @visible.setter
    def visible(self, value: bool) -> None:
        self._h.visible = value


class LiveInput:
    """One live setting: a slider (``span`` given) or a number field, its refusal line, and
    the debounced path to the server. ``lo``/``hi`` are the server's range [the setting's
    unit]; ``submit`` sends a value through the loop's validated command path."""

    def __init__(
        self,
        gui,
        label: str,
        *,
        lo: float,
        hi: float,
        step: float,
        submit: Submit,
        span: tuple[float, float] | None = None,
        initial: float | None = None,
        hint: str | None = None,
        what: str | None = None,
        decimals: int | None = None,
    ) -> None:
        self.lo, self.hi, self.submit = lo, hi, submit
        self.what = what or label
        self.slider = span is not None
        v0 = initial if initial is not None else (span[0] if span else lo)
        if span is not None:
            self.handle = gui.add_slider(label, min=span[0], max=span[1], step=step, initial_value=v0, hint=hint)
        else:
            # no min/max: the browser would clamp a typed value on blur and send the clamp
            self.handle = gui.add_number(label, v0, step=step, hint=hint)
            if decimals is not None:  # shown; viser derives 4 from a 1e-4 step, and 8.87e-5 would read 0.0001
                self.handle.precision = decimals
        self.note = Html(gui, "", visible=False)
        self._lock = threading.RLock()
        self._server: float | None = None
        self._pending: tuple[float, object] | None = None
        self._timer: threading.Timer | None = None
        self._in_flight = False
        self._echo: tuple[tuple[float, float], float] | None = None
        self._restore = False
        self.handle.on_update(self._on_update)

    @property
    def busy(self) -> bool:
        """a user's value is waiting or on its way"""
        with self._lock:
            return self._timer is not None or self._in_flight

    # --- from the browser --------------------------------------------------------------
    def _on_update(self, e) -> None:
        if e.client is None:  # a write from Python, not the user
            return
        v = float(self.handle.value)
        now = time.monotonic()
        with self._lock:
            if self._echo is not None and now < self._echo[1] and v in self._echo[0]:
                return  # the browser clamped a value beyond its old track
            if self.slider:
                lo_t, hi_t = self.handle.min, self.handle.max
                if not lo_t <= v <= hi_t:
                    self._echo = ((float(lo_t), float(hi_t)), now + CLAMP_ECHO_S)
            if not math.isfinite(v) or not self.lo <= v <= self.hi:
                self._cancel()
                self._refuse(
                    e.client,
                    f"{self.what} = {fmt_value(v)} is outside [{fmt_value(self.lo)}, {fmt_value(self.hi)}]",
                )
                return
            if self.slider:
                self._fit_track(v)
            self._cancel()
            if self._server is not None and v == self._server:
                return
            self._pending = (v, e.client)
            self._timer = threading.Timer(QUIET_S, self._fire)
            self._timer.daemon = True
            self._timer.start()

    def _cancel(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
        self._timer, self._pending = None, None

    def _fire(self) -> None:
        with self._lock:
            if self._pending is None or threading.current_thread() is not self._timer:
                return
            (v, client), self._pending, self._timer = self._pending, None, None
            self._in_flight = True
        try:
            err = self.submit(client, v)
        except Exception as exc:  # a refused value must not kill the timer silently
            err = f"{type(exc).__name__}: {exc}"
        with self._lock:
            self._in_flight = False
            if err is None:
                self._server = v
                self.note.visible = False
            elif self._timer is None:
                self._refuse(client, err)

    def _refuse(self, client, why: str) -> None:
        kept = f"; kept {fmt_value(self._server)}" if self._server is not None else ""
        self.note.content = f"<div style='color:#c92a2a;font-size:12px;margin-top:-4px'>refused: {why}{kept}</div>"
        self.note.visible = True
        if client is not None:
            client.add_notification("Refused", why + kept, color="red", auto_close_seconds=6.0)
        self._restore = True  # the sync thread puts the server's value back (only it writes server state)

    def _fit_track(self, v: float) -> None:
        """Grow the slider's track to hold ``v`` (never shrink, never clamp)."""
        if v > self.handle.max:
            self.handle.max = nice_ceil(v, self.hi)
        if v < self.handle.min:
            self.handle.min = -nice_ceil(-v, -self.lo) if v < 0 else self.lo

    # --- from the server ---------------------------------------------------------------
    def show(self, v: float) -> None:
        """The server's value (sync thread): written when it changed (or after a refusal),
        unless the user's own value is pending. Never on every tick: viser takes a typed
        value into the handle before its callback runs, and a write in between would put the
        old value back over it."""
        with self._lock:
            changed = self._server is None or float(v) != self._server
            self._server = float(v)
            if self._timer is not None or self._in_flight or not (changed or self._restore):
                return
            self._restore = False
            if self.slider:
                self._fit_track(self._server)
            if self.handle.value != self._server:
                self.handle.value = self._server
