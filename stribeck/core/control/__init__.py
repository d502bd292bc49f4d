"""Controllers: one file each, a gains dataclass plus a pure compiled step.

Kinds (the names of ``shared/RIG.md``): ``open_loop``, ``pi``, ``pid``, ``nfl``, and beyond the
paper ``nfl_adaptive`` (:mod:`stribeck.core.control.adaptive`) and ``lugre`` (:mod:`stribeck.core.control.lugre`).
Each step is a function of explicit state; the state lives with the caller
(:class:`stribeck.core.loop.ClosedLoop`), never inside the controller.
"""

from stribeck.core.control.gains import (
    GAIN_RANGES,
    GAIN_UNITS,
    LuGreGains,
    NFLAdaptiveGains,
    NFLGains,
    PIDGains,
    PIGains,
)

CONTROLLERS = ("open_loop", "pi", "pid", "nfl", "nfl_adaptive", "lugre")
KIND = {name: i for i, name in enumerate(CONTROLLERS)}

__all__ = [
    "CONTROLLERS",
    "GAIN_RANGES",
    "GAIN_UNITS",
    "KIND",
    "LuGreGains",
    "NFLAdaptiveGains",
    "NFLGains",
    "PIDGains",
    "PIGains",
]
