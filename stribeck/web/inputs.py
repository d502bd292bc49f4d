"""Inputs that change the live rig: the page sends exactly the number typed, once, and never
a value the user did not enter.

- A typed value lives in a text field, never in the browser's number box: that box drops a
  typed "." on its way back from the store (37.5 typed became 375) and clamps on blur.
- A value is committed once its text has been still for ``QUIET_S`` and reads as a complete
  number (:mod:`stribeck.web.numbers`): the prefixes typed on the way ("3", "37", "37.") are never
  sent, and Enter, Tab or a click elsewhere leave the text still, so they commit it too.
  Text that is no number, or one outside the server's range, is refused beside the field.
- A write from Python (the sync thread showing the server's value) fires viser's callback
  with ``client=None``; such events are not the user's and are never sent.

Here: the field a button reads (:class:`NumberField`) and the lines beside it; the input of a
live setting, with its slider, is :class:`stribeck.web.liveinput.LiveInput`.
"""

from __future__ import annotations

import math
import threading

from stribeck.web.numbers import Typed, fmt_number, fmt_value, read_number

QUIET_S = 0.6
"""typed text is committed once it has not changed for this long [s]: longer than the pause
between two keys of one number"""


def outside(v: float, lo: float, hi: float) -> str:
    return f"{fmt_value(v)} is outside [{fmt_value(lo)}, {fmt_value(hi)}]"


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


class Note:
    """The line under a field: why a value was refused (viser's notifications are global and
    far from the field), or that the text is not a number yet."""

    REFUSED = "<div style='color:#c92a2a;font-size:12px;margin-top:-4px' data-display='refused'>refused: {}</div>"
    WAITING = "<div style='color:#666;font-size:12px;margin-top:-4px'>{}: nothing sent</div>"

    def __init__(self, gui) -> None:
        self._h = Html(gui, "", visible=False)

    def refused(self, why: str) -> None:
        self._show(self.REFUSED.format(why))

    def waiting(self, why: str) -> None:
        self._show(self.WAITING.format(why))

    def clear(self) -> None:
        if self._h.visible:
            self._h.visible = False

    def _show(self, content: str) -> None:
        self._h.content = content
        self._h.visible = True


class NumberField:
    """A typed number read when a button uses it (a capture's length, a reference's
    amplitude): ``typed()`` gives exactly the number in the field, or raises ValueError
    with the reason; text that will not do is marked under the field as it is typed."""

    def __init__(
        self,
        gui,
        label: str,
        initial: float,
        *,
        lo: float = -math.inf,
        hi: float = math.inf,
        integer: bool = False,
        **kw,
    ) -> None:
        self.label, self.lo, self.hi, self.integer = label, lo, hi, integer
        self.handle = gui.add_text(label, fmt_number(initial), **kw)
        self.note = Note(gui)
        self._timer: threading.Timer | None = None
        self._lock = threading.Lock()
        self.handle.on_update(self._on_update)

    @property
    def visible(self) -> bool:
        return self.handle.visible

    @visible.setter
    def visible(self, value: bool) -> None:
        self.handle.visible = value
        if not value:
            self.note.clear()

    def typed(self) -> float:
        r = self.check(read_number(self.handle.value))
        if r.value is None:
            raise ValueError(f"{self.label}: {r.why}")
        return r.value

    def check(self, r: Typed) -> Typed:
        """``r`` refused when outside [lo, hi], or not whole where a count is asked for."""
        if r.value is not None and self.integer and not r.value.is_integer():
            return Typed(r.text, why=f"{self.label} = {fmt_value(r.value)} is not a whole number")
        if r.value is not None and not self.lo <= r.value <= self.hi:
            why = f"{self.label} = {outside(r.value, self.lo, self.hi)}"
            return Typed(r.text, why=why)
        return r

    def _on_update(self, e) -> None:
        if e.client is None:
            return
        with self._lock:
            if self._timer is not None:
                self._timer.cancel()
            self._timer = threading.Timer(QUIET_S, self._mark)
            self._timer.daemon = True
            self._timer.start()

    def _mark(self) -> None:
        r = self.check(read_number(self.handle.value))
        if r.value is not None:
            self.note.clear()
        elif r.incomplete:
            self.note.waiting(r.why)
        else:
            self.note.refused(r.why)
