"""What a diagnosis could not do on a recording, said rather than raised: a candidate that cannot
be fitted (too few samples where its channel is read), a refit that leaves its bounds, a step
that fails on what the rig recorded. Each becomes an entry of the JSON's ``limits`` and the rest
of the diagnosis goes on without it."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TypeVar

import numpy as np

T = TypeVar("T")

RECOVERABLE = (ValueError, ArithmeticError, IndexError, RuntimeError, np.linalg.LinAlgError)
"""what a numerical step raises on data it cannot use (torch raises RuntimeError and IndexError,
a refit out of range ParameterError, a ValueError); a bug of another kind still stops the run"""


@dataclass(frozen=True, slots=True)
class Limit:
    """One thing the diagnosis could not do, and why."""

    step: str
    """the step of the pipeline, as the progress names it, or ``candidate <name>``"""
    reason: str
    consequence: str
    """what the diagnosis did instead"""

    def to_json(self) -> dict:
        return {"step": self.step, "reason": self.reason, "consequence": self.consequence}


@dataclass(slots=True)
class Limits:
    """The limits met in one diagnosis, in the order met."""

    entries: list[Limit] = field(default_factory=list)

    def attempt(self, step: str, consequence: str, fn: Callable[[], T], fallback: T) -> T:
        """``fn()``, or ``fallback`` with the failure recorded as a limit."""
        try:
            return fn()
        except RECOVERABLE as e:
            self.entries.append(Limit(step, f"{type(e).__name__}: {e}", consequence))
            return fallback

    def to_json(self) -> list[dict]:
        return [e.to_json() for e in self.entries]
