"""What a sweep may vary: every parameter by its path (``gains.nfl.kv``,
``effects.payload.mass_factor``, ``weights.W2.1``, ``unit.seed``), with its type, range and
unit, and the tasks it applies to. Ranges are the ones the project's own dataclasses accept,
so a value the sweep lets through is one the rig accepts."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from stribeck.core.control.gains import GAIN_RANGES, GAIN_UNITS
from stribeck.core.errors import ParameterError
from stribeck.core.params import PAPER_MASK, TRIP_LIMITS, W1_LIMIT_PER_RPS, W2_LIMIT_A
from stribeck.core.standin.effects import CATALOGUE
from stribeck.core.standin.scenarios import scenario_names

TASKS = ("track", "diagnose", "identify-train-track")
"""``track``: RMS per cycle; ``diagnose``: record a gap-benchmark case and diagnose it;
``identify-train-track``: identify the unit, train the network on it, track with it"""

SWEPT_CONTROLLERS = ("pid", "nfl")
PROTOCOLS = ("gap-probe", "tracking")


@dataclass(frozen=True)
class Param:
    """One parameter a sweep may set."""

    path: str
    kind: type
    """float, int, str or bool"""
    lo: float = -math.inf
    hi: float = math.inf
    choices: tuple = ()
    unit: str = "-"
    tasks: tuple[str, ...] = TASKS

    def check(self, value, where: str):
        """``value`` as this parameter's type, or a :class:`ParameterError` naming ``where``."""
        if self.choices:
            if value not in self.choices:
                raise ParameterError(f"{where}: {self.path} must be one of {list(self.choices)}, got {value!r}")
            return value
        if self.kind is bool:
            if not isinstance(value, bool):
                raise ParameterError(f"{where}: {self.path} must be true or false, got {value!r}")
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(f"{where}: {self.path} must be a number [{self.unit}], got {value!r}")
        if not math.isfinite(value):
            raise ParameterError(f"{where}: {self.path} must be finite, got {value!r}")
        if self.kind is int:
            if value != int(value):
                raise ParameterError(f"{where}: {self.path} must be a whole number, got {value!r}")
            value = int(value)
        else:
            value = float(value)
        if not self.lo <= value <= self.hi:
            raise ParameterError(f"{where}: {self.path}={value} out of range [{self.lo:g}, {self.hi:g}] [{self.unit}]")
        return value


_TRACKING = ("track", "identify-train-track")


def _fixed() -> dict[str, Param]:
    out = {
        "controller": Param("controller", str, choices=SWEPT_CONTROLLERS, tasks=_TRACKING),
        "gain_set": Param("gain_set", str, choices=("sim", "exp"), tasks=_TRACKING),
        "rig": Param("rig", str, choices=("nominal", "standin")),
        "scenario": Param("scenario", str, choices=("none", *scenario_names())),
        "spread": Param("spread", bool),
        "cycles": Param("cycles", int, 1, 1000, unit="cycles", tasks=_TRACKING),
        "protocol": Param("protocol", str, choices=PROTOCOLS, tasks=("diagnose",)),
        "unit.seed": Param("unit.seed", int, 0, 2**31 - 1),
        # |omega_d| beyond the overspeed trip cannot be tracked at all
        "reference.amplitude_rps": Param(
            "reference.amplitude_rps", float, 0.0, TRIP_LIMITS.overspeed_rps, unit="rps", tasks=_TRACKING
        ),
        "reference.frequency_rad_s": Param(
            "reference.frequency_rad_s", float, 0.01, 100.0, unit="rad/s", tasks=_TRACKING
        ),
    }
    for c in SWEPT_CONTROLLERS:
        for g, (lo, hi) in GAIN_RANGES[c].items():
            out[f"gains.{c}.{g}"] = Param(f"gains.{c}.{g}", float, lo, hi, unit=GAIN_UNITS[c][g], tasks=_TRACKING)
    for i in range(3):
        out[f"weights.W2.{i}"] = Param(f"weights.W2.{i}", float, -W2_LIMIT_A, W2_LIMIT_A, unit="A", tasks=("track",))
        for j in range(2):
            if PAPER_MASK[i, j]:  # a pruned input has no weight to vary
                out[f"weights.W1.{i}.{j}"] = Param(
                    f"weights.W1.{i}.{j}", float, -W1_LIMIT_PER_RPS, W1_LIMIT_PER_RPS, unit="1/rps", tasks=("track",)
                )
    for name, cls in CATALOGUE.items():
        out[f"effects.{name}"] = Param(f"effects.{name}", bool)  # true: the effect with its defaults
        for f in fields(cls):
            path = f"effects.{name}.{f.name}"
            if f.name in cls.CHOICES:
                out[path] = Param(path, type(cls.CHOICES[f.name][0]), choices=cls.CHOICES[f.name])
                continue
            lo, hi = cls.LIMITS.get(f.name, (-math.inf, math.inf))
            unit = f.name.rsplit("_", 1)[-1] if "_" in f.name else "-"
            out[path] = Param(path, int if f.name in cls.INTEGER else float, lo, hi, unit=unit)
    return out


PARAMS: dict[str, Param] = _fixed()
"""every parameter a sweep spec may name, by path"""


def param(path: str, where: str, task: str) -> Param:
    """The parameter at ``path``, or a :class:`ParameterError` that names it and ``where``."""
    p = PARAMS.get(path)
    if p is None:
        head = path.split(".")[0]
        near = sorted(k for k in PARAMS if k.split(".")[0] == head)
        hint = f"; {head}.* has {', '.join(near[:12])}{' ...' if len(near) > 12 else ''}" if near else ""
        raise ParameterError(f"{where}: unknown parameter path {path!r}{hint}")
    if task not in p.tasks:
        raise ParameterError(f"{where}: parameter {path!r} does not apply to task {task!r}")
    return p
