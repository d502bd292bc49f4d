"""Tracking tasks beyond the paper's sine (``stribeck compare --task``): each a reference, its cycle for the RMS
criterion, and for ``payload-step`` a scheduled change of the stand-in's payload.

- ``paper``: 12 sin(2.5 t) [rps], a cycle of 2.51 s with 2 reversals (the paper's Table 1);
- ``low-velocity``: 0.2 sin(0.5 t) [rps], 12.6 s, 2 reversals: never above 0.2 rps, all in the
  Stribeck dip and stiction;
- ``reversals``: 6 sin(2.5 t) + 8 sin(12.5 t) [rps], 2.51 s, 10 reversals: friction changes sign
  ten times a cycle, out of lobes of 3.2, 9.9 and 14 rps;
- ``payload-step``: the paper's sine, the carriage's mass x2 from cycle 10 on (the stand-in's
  ``payload`` effect).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from stribeck.core.errors import ParameterError
from stribeck.core.params import NOMINAL_RIG, TRACK_FREQUENCY_RAD_S
from stribeck.core.reference import PAPER_REFERENCE, Sine, sum_of_sines

TASKS = ("paper", "low-velocity", "reversals", "payload-step")
LOW_VELOCITY = Sine(0.2, 0.5)
"""0.2 sin(0.5 t) [rps]"""
REVERSAL_TERMS = ((6.0, TRACK_FREQUENCY_RAD_S), (8.0, 5 * TRACK_FREQUENCY_RAD_S))
"""6 sin(2.5 t) + 8 sin(12.5 t) [rps]: project's choice. The fifth harmonic outweighs the
fundamental's slope near its zeros, so each cycle of the paper's period reverses 10 times (the
paper's sine: 2), at speeds between reversals of 3.2, 9.9 and 14 rps; |omega_d| <= 14 rps and
|theta_d| <= 6.1 rev stay inside the trips and the stroke."""
PAYLOAD_STEP_CYCLE = 10
PAYLOAD_STEP_FACTOR = 2.0
"""the payload task: the carriage's mass (and reflected inertia) x2 from the start of cycle 10"""


@dataclass(frozen=True)
class Task:
    name: str
    reference: object
    """a reference of :mod:`stribeck.core.reference` with a ``period_s`` [s]"""
    payload_step_cycle: int | None = None
    """the cycle at whose start the payload changes (None: no change)"""
    payload_factor: float = 1.0
    """the carriage's mass is multiplied by this at that cycle"""

    @property
    def period_s(self) -> float:
        return self.reference.period_s


def check_task(name: str) -> str:
    if name not in TASKS:
        raise ParameterError(f"unknown task {name!r}; choose one of {', '.join(TASKS)}")
    return name


def make_task(name: str, cycles: int = 20, dt_s: float = NOMINAL_RIG.dt_s) -> Task:
    """The task ``name`` (one of TASKS) for a run of ``cycles`` cycles (a tabulated reference
    is made that long)."""
    check_task(name)
    if name == "paper":
        return Task(name, PAPER_REFERENCE)
    if name == "low-velocity":
        return Task(name, LOW_VELOCITY)
    if name == "reversals":
        period = 2.0 * math.pi / TRACK_FREQUENCY_RAD_S
        return Task(name, sum_of_sines(REVERSAL_TERMS, cycles * period, dt_s, "reversals"))
    return Task(name, PAPER_REFERENCE, PAYLOAD_STEP_CYCLE, PAYLOAD_STEP_FACTOR)


def with_payload(standin, factor: float):
    """``standin`` with its carriage's mass times ``factor`` (a ``payload`` effect added, or the
    present one's ``mass_factor`` multiplied)."""
    from stribeck.core.standin import make_effect

    p = standin.effect("payload")
    now = 1.0 if p is None else p.mass_factor
    others = [e for e in standin.effects if e.name != "payload"]
    return standin.with_effects([*others, make_effect("payload", mass_factor=now * factor)])


def plant_changes(task: Task, standin) -> tuple:
    """The ``changes`` argument of :func:`stribeck.core.experiments.track.track` for ``task`` on ``standin``."""
    if task.payload_step_cycle is None:
        return ()
    if standin is None:
        raise ParameterError("the payload step changes a stand-in: use a stand-in rig (a nominal one: no effects)")
    return ((task.payload_step_cycle, with_payload(standin, task.payload_factor)),)
