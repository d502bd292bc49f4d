"""Controller gains as frozen dataclasses, validated when built (finite, within range)."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from stribeck.core.errors import ParameterError

# (min, max) accepted for each gain. Wide enough for any sane tuning; a value outside is a typo.
GAIN_RANGES: dict[str, dict[str, tuple[float, float]]] = {
    "pid": {"kp": (0.0, 10.0), "ki": (0.0, 1000.0), "kd": (0.0, 1.0), "n": (1.0, 10000.0)},
    "pi": {"kp": (0.0, 10.0), "ki": (0.0, 1000.0)},
    "nfl": {"kp": (0.0, 1e6), "kv": (0.0, 1e5)},
    "nfl_adaptive": {"kp": (0.0, 1e6), "kv": (0.0, 1e5)},
    "lugre": {
        "kp": (0.0, 1e6),
        "kv": (0.0, 1e5),
        "sigma0": (0.1, 1e4),
        "sigma1": (0.0, 10.0),
        "F_C": (0.0, 1.5),
        "F_S": (0.001, 1.5),
        "omega_s": (0.001, 10.0),
        "F_v": (0.0, 0.1),
    },
}

GAIN_UNITS: dict[str, dict[str, str]] = {
    "pid": {"kp": "A/rps", "ki": "A/rev", "kd": "A*s/rps", "n": "rad/s"},
    "pi": {"kp": "A/rps", "ki": "A/rev"},
    "nfl": {"kp": "1/s^2", "kv": "1/s"},
    "nfl_adaptive": {"kp": "1/s^2", "kv": "1/s"},
    "lugre": {
        "kp": "1/s^2",
        "kv": "1/s",
        "sigma0": "A/rev",
        "sigma1": "A/rps",
        "F_C": "A",
        "F_S": "A",
        "omega_s": "rps",
        "F_v": "A/rps",
    },
}


class _Gains:
    controller = ""

    def __post_init__(self) -> None:
        for f in fields(self):  # type: ignore[arg-type]
            value = getattr(self, f.name)
            lo, hi = GAIN_RANGES[self.controller][f.name]
            if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
                raise ParameterError(f"{self.controller} gain {f.name} must be a finite number, got {value!r}")
            if not lo <= value <= hi:
                raise ParameterError(f"{self.controller} gain {f.name}={value} outside [{lo}, {hi}]")


@dataclass(frozen=True)
class PIDGains(_Gains):
    """PID on the velocity error, derivative filtered by N: D(s) = kd*s/(1 + s/n)."""

    controller = "pid"
    kp: float
    """[A/rps]"""
    ki: float
    """[A/rev] (A per rps*s)"""
    kd: float
    """[A*s/rps]"""
    n: float = 100.0
    """derivative filter [rad/s]"""


@dataclass(frozen=True)
class PIGains(_Gains):
    """PI velocity controller (identification)."""

    controller = "pi"
    kp: float
    """[A/rps]"""
    ki: float
    """[A/rev]"""


@dataclass(frozen=True)
class NFLGains(_Gains):
    """NFL outer PD loop, eq. (3.2): u = J'(dw_d + kv*e_w + kp*e_th) + F_hat."""

    controller = "nfl"
    kp: float
    """position gain [1/s^2]"""
    kv: float
    """velocity gain [1/s]"""


@dataclass(frozen=True)
class NFLAdaptiveGains(NFLGains):
    """The NFL's outer loop of ``nfl_adaptive`` (its adaptation: :class:`stribeck.core.params.AdaptationSettings`)."""

    controller = "nfl_adaptive"


@dataclass(frozen=True)
class LuGreGains(NFLGains):
    """``lugre``: the NFL's outer loop with a LuGre observer for F_hat (:mod:`stribeck.core.control.lugre`)."""

    controller = "lugre"
    sigma0: float = 40.0
    """bristle stiffness [A/rev]"""
    sigma1: float = 0.072
    """bristle damping at rest [A/rps]"""
    F_C: float = 0.092
    """Coulomb level [A]"""
    F_S: float = 0.110
    """static level [A]"""
    omega_s: float = 0.32
    """Stribeck velocity [rps]"""
    F_v: float = 0.00123
    """viscous coefficient [A/rps]"""
