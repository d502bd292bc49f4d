"""The input of one live setting: a text field for the exact number typed, a slider as its
track, and the path to the server; what is sent and when follows :mod:`stribeck.web.inputs`.

- A slider, where there is one, is the same value's track: a drag commits the value it rests
  on. Its track is its default span, grown to hold the server's value (never clamped), and
  back to the default once the value is inside it again.
- A write from Python (the sync thread showing the server's value) fires viser's callback
  with ``client=None``; such events are not the user's and are never sent.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable

from stribeck.web.inputs import QUIET_S, Note, outside
from stribeck.web.numbers import Typed, fmt_number, fmt_value, read_number

DRAG_QUIET_S = 0.25
"""a slider's value is committed once it has rested this long [s]"""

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


class LiveInput:
    """One live setting: a text field for its exact typed value, a slider as its track
    (``span`` given), the line under them, and the path to the server. ``lo``/``hi`` are the
    server's range [the setting's unit]; ``submit`` sends a value through the loop's
    validated command path."""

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
    ) -> None:
        self.lo, self.hi, self.submit = lo, hi, submit
        self.what = what or label
        self.span = span
        v0 = initial if initial is not None else (span[0] if span else lo)
        self.handle = gui.add_text(label, fmt_number(v0), hint=hint)
        self.slider = None
        if span is not None:
            self.slider = gui.add_slider("", min=span[0], max=span[1], step=step, initial_value=v0)
            self.slider.on_update(self._on_drag)
        self.note = Note(gui)
        self._lock = threading.RLock()
        self._server: float | None = None
        self._shown: float | None = v0
        self._timer: threading.Timer | None = None
        self._in_flight = False
        self._restore = False
        self._text = self.handle.value  # the field's text as this side last wrote or heard it
        self._rest = self.slider.value if self.slider is not None else None  # the same for the slider
        self.handle.on_update(self._on_text)

    @property
    def busy(self) -> bool:
        """a user's value is waiting or on its way"""
        with self._lock:
            return self._timer is not None or self._in_flight

    # --- from the browser --------------------------------------------------------------
    def _on_text(self, e) -> None:
        if e.client is not None:
            with self._lock:
                self._text = self.handle.value
            self._wait(QUIET_S, lambda: read_number(self.handle.value), e.client)

    def _on_drag(self, e) -> None:
        if e.client is not None:
            with self._lock:
                v = self._rest = float(self.slider.value)
            self._wait(DRAG_QUIET_S, lambda: Typed(fmt_number(v), value=v), e.client)

    def _wait(self, quiet_s: float, read: Callable[[], Typed], client) -> None:
        """Commit what ``read`` gives once nothing changed for ``quiet_s``."""
        with self._lock:
            if self._timer is not None:
                self._timer.cancel()
            timer = threading.Timer(quiet_s, lambda: self._fire(timer, read, client))
            self._timer = timer
            timer.daemon = True
            timer.start()

    def _fire(self, timer, read: Callable[[], Typed], client) -> None:
        with self._lock:
            if timer is not self._timer:
                return  # a newer key or drag replaced it
            self._timer = None
            r = read()
            if r.value is None:
                if r.incomplete:
                    self.note.waiting(r.why)
                else:
                    self._refuse(client, f"{self.what} = {r.why}")
                return
            v = r.value
            if not self.lo <= v <= self.hi:
                self._refuse(client, f"{self.what} = {outside(v, self.lo, self.hi)}")
                return
            if v == self._server:
                self.note.clear()
                self._restore = True  # the other widget may still show its own value
                return
            self._in_flight = True
        try:
            err = self.submit(client, v)
        except Exception as exc:  # a refused value must not kill the timer silently
            err = f"{type(exc).__name__}: {exc}"
        with self._lock:
            self._in_flight = False
            if err is None:
                self._server = v
                self._restore = True  # the slider (or the text) follows the committed value
                self.note.clear()
            elif self._timer is None:
                self._refuse(client, err)

    def _refuse(self, client, why: str) -> None:
        kept = f"; kept {fmt_value(self._server)}" if self._server is not None else ""
        self.note.refused(why + kept)
        if client is not None:
            client.add_notification("Refused", why + kept, color="red", auto_close_seconds=6.0)
        self._restore = True  # the sync thread puts the server's value back (only it writes server state)

    # --- from the server ---------------------------------------------------------------
    def show(self, v: float) -> None:
        """The server's value (sync thread): written when it changed (or after a commit or a
        refusal), unless the user's own value is pending. Never on every tick: viser takes
        typed text into the handle before its callback runs, and a write in between would
        put the old value back over it; text this side has not heard of yet is such a value."""
        with self._lock:
            v = float(v)
            changed = self._server is None or v != self._server
            self._server = v
            if self._timer is not None or self._in_flight or not (changed or self._restore):
                return
            dragged = self.slider is not None and self.slider.value != self._rest
            if self.handle.value != self._text or dragged:
                return  # a user's text or drag whose callback has not run yet: it commits or refuses it
            self._restore = False
            if read_number(self.handle.value).value != v:
                self.handle.value = fmt_number(v)
                self._text = self.handle.value
            if self.slider is not None:
                self._move_slider(v)

    def _move_slider(self, v: float) -> None:
        """The track: the default span, grown to hold ``v``; bounds that widen are set before
        the value, bounds that narrow after it, so the browser never clamps."""
        lo0, hi0 = self.span
        hi_t = hi0 if v <= hi0 else nice_ceil(v, self.hi)
        lo_t = lo0 if v >= lo0 else (-nice_ceil(-v, -self.lo) if v < 0 else self.lo)
        s = self.slider
        if hi_t > s.max:
            s.max = hi_t
        if lo_t < s.min:
            s.min = lo_t
        if s.value != v:
            s.value = v
            self._rest = s.value  # as viser holds it (it casts to the initial value's type)
        if hi_t < s.max:
            s.max = hi_t
        if lo_t > s.min:
            s.min = lo_t
