"""What a typed number means: a complete number, text that can still become one, or text
that never will. Pure: the panel's fields decide from this what to send."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

COMPLETE = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")
"""a decimal number as an engineer types it: 37.5, -2, .5, 5., 1e-3, 2.5E+4"""
PREFIX = re.compile(r"[+-]?(\d*\.?\d*)([eE][+-]?)?")
"""text on its way to a number: '', '-', '.', '1e', '1e-'"""


@dataclass(frozen=True)
class Typed:
    """The reading of a field's text: ``value`` when complete, else ``why`` it is not
    (``incomplete`` when more keys could still make it a number)."""

    text: str
    value: float | None = None
    why: str | None = None
    incomplete: bool = False


def read_number(text: str) -> Typed:
    s = text.strip()
    if COMPLETE.fullmatch(s):
        v = float(s)
        if not math.isfinite(v):
            return Typed(text, why=f"'{s}' is too large")
        return Typed(text, value=v)
    if not s:
        return Typed(text, why="empty", incomplete=True)
    if PREFIX.fullmatch(s):
        return Typed(text, why=f"'{s}' is not a complete number", incomplete=True)
    if re.fullmatch(r"[+-]?\d*,\d+", s):
        return Typed(text, why=f"'{s}': use a point as the decimal separator")
    return Typed(text, why=f"'{s}' is not a number")


def fmt_number(v: float) -> str:
    """The shortest text that reads back as exactly ``v``: 500, 37.5, 0.001, 8.87e-05."""
    s = repr(float(v))
    return s[:-2] if s.endswith(".0") else s


def fmt_value(v: float) -> str:
    """A value in a message, to six significant digits."""
    return f"{v:.6g}"
