"""Test-only effects that the diagnosis's catalogue does not hold: a force that changes along
the stroke, a quadratic drag and a disturbance locked to the drum's angle.

They exist to check that the diagnosis says "not in the catalogue" instead of naming a
catalogue effect, and that its remainder names the right variable. They are not in
:data:`stribeck.core.standin.effects.CATALOGUE`, so no option, scenario, panel or candidate knows them;
``stribeck/core/diagnosis`` never imports this module outside its benchmark harness (tested). Each is a
frozen dataclass like the catalogue's effects; ``to_kernel`` writes its parameters into the
kernel's vector and returns its flag (:func:`stribeck.core.standin.kernel.external_force_A`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from stribeck.core.params import RigParams
from stribeck.core.standin import kernel as K
from stribeck.core.standin.effects import Effect


@dataclass(frozen=True)
class StrokeForce(Effect):
    """A force that changes along the stroke, the same in both directions (a cable or hose
    dragged along, a return spring): F = slope*(x - center) [A], x the carriage position."""

    name: ClassVar[str] = "stroke_force"
    slope_A_per_m: float = 0.4
    center_m: float = 0.05
    RANGES: ClassVar = {"slope_A_per_m": (0.25, 0.6), "center_m": (0.0, 0.1)}
    LIMITS: ClassVar = {"slope_A_per_m": (-10.0, 10.0), "center_m": (-0.15, 0.15)}
    variable: ClassVar[str] = "position"

    @classmethod
    def draw(cls, rng: np.random.Generator) -> StrokeForce:
        sign = 1.0 if rng.random() < 0.5 else -1.0
        return cls(slope_A_per_m=sign * float(rng.uniform(0.25, 0.6)), center_m=float(rng.uniform(0.0, 0.1)))

    def to_kernel(self, ep: np.ndarray, rig: RigParams) -> int:
        ep[K.E_STROKE_SLOPE], ep[K.E_STROKE_CENTER] = self.slope_A_per_m, self.center_m
        return K.F_STROKE


@dataclass(frozen=True)
class QuadraticDrag(Effect):
    """A drag that grows with the square of the speed (air or fluid drag, a fan on the shaft):
    F = c*omega*|omega| [A], omega the motor velocity [rps]."""

    name: ClassVar[str] = "quadratic_drag"
    c_A_per_rps2: float = 4e-4
    RANGES: ClassVar = {"c_A_per_rps2": (2.5e-4, 6e-4)}
    LIMITS: ClassVar = {"c_A_per_rps2": (0.0, 0.01)}
    variable: ClassVar[str] = "speed"

    def to_kernel(self, ep: np.ndarray, rig: RigParams) -> int:
        ep[K.E_DRAG_C] = self.c_A_per_rps2
        return K.F_DRAG


@dataclass(frozen=True)
class DrumRipple(Effect):
    """A disturbance locked to the drum's angle (an eccentric drum, a string wound unevenly):
    amplitude*sin(2*pi*order*theta_drum + phase) [A], theta_drum = theta/gear ratio [rev]; an
    order that is not a multiple of the gear ratio is a fraction of a motor revolution, which
    cogging (whole orders per motor revolution) does not cover."""

    name: ClassVar[str] = "drum_ripple"
    amplitude_A: float = 0.02
    per_drum_rev: int = 1
    phase_rad: float = 0.0
    INTEGER: ClassVar = ("per_drum_rev",)
    RANGES: ClassVar = {"amplitude_A": (0.015, 0.03), "per_drum_rev": (1, 5), "phase_rad": (0.0, 2 * math.pi)}
    LIMITS: ClassVar = {"amplitude_A": (0.0, 1.0), "per_drum_rev": (1, 100), "phase_rad": (-100.0, 100.0)}
    variable: ClassVar[str] = "angle"

    def to_kernel(self, ep: np.ndarray, rig: RigParams) -> int:
        ep[K.E_DRUM_AMP], ep[K.E_DRUM_ORDER] = self.amplitude_A, self.per_drum_rev / rig.gear_ratio
        ep[K.E_DRUM_PHASE] = self.phase_rad
        return K.F_DRUM


OUTSIDE: dict[str, type[Effect]] = {c.name: c for c in (StrokeForce, QuadraticDrag, DrumRipple)}
"""the test-only effects by identifier; ``variable`` says what the remainder should name"""
