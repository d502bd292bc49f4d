"""The effects the nominal model leaves out (``shared/RIG.md``, "Beyond the nominal model").

Each effect is one frozen dataclass: its parameters with units in their names, a default in
the datasheet's realistic range, ``RANGES`` (the range where the effect is plainly visible in
a gap probe; the withheld-effect benchmark draws from it) and ``LIMITS`` (what the model
accepts at all). The physics lives in :mod:`stribeck.core.standin.kernel`; here are only the values.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import ClassVar

import numpy as np

from stribeck.core.errors import ParameterError


@dataclass(frozen=True)
class Effect:
    name: ClassVar[str] = ""
    RANGES: ClassVar[dict[str, tuple[float, float]]] = {}
    LIMITS: ClassVar[dict[str, tuple[float, float]]] = {}
    INTEGER: ClassVar[tuple[str, ...]] = ()
    CHOICES: ClassVar[dict[str, tuple]] = {}

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in self.CHOICES:
                if v not in self.CHOICES[f.name]:
                    raise ParameterError(f"{self.name}.{f.name} must be one of {self.CHOICES[f.name]}, got {v!r}")
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ParameterError(f"{self.name}.{f.name} must be a finite number, got {v!r}")
            if f.name in self.INTEGER and v != int(v):
                raise ParameterError(f"{self.name}.{f.name} must be a whole number, got {v!r}")
            lo, hi = self.LIMITS.get(f.name, (-math.inf, math.inf))
            if not lo <= v <= hi:
                raise ParameterError(f"{self.name}.{f.name}={v} out of range [{lo}, {hi}]")

    def params(self) -> dict:
        return asdict(self)

    @classmethod
    def draw(cls, rng: np.random.Generator) -> Effect:
        """Parameters drawn uniformly from the realistic ranges (whole numbers where integer)."""
        kw = {}
        for k, (lo, hi) in cls.RANGES.items():
            kw[k] = int(rng.integers(int(lo), int(hi) + 1)) if k in cls.INTEGER else float(rng.uniform(lo, hi))
        for k, choices in cls.CHOICES.items():
            kw[k] = choices[int(rng.integers(len(choices)))]
        return cls(**kw)


@dataclass(frozen=True)
class DynamicFriction(Effect):
    """LuGre bristles (Canudas de Wit et al. 1995) with the unit's own Stribeck curve g(omega) as
    steady state: dz/dt = omega - sigma0*|omega|*z/g(omega), F = sigma0*z + sigma1(omega)*dz/dt
    + F_v*omega. The damping falls with speed, sigma1(omega) = sigma1*exp(-(omega/omega_d)^2),
    so that sigma1(omega)*|omega| <= 4*g(omega) everywhere: then F*omega >= d/dt(sigma0*z^2/2)
    and the model is dissipative (a constant sigma1 is not; see tests)."""

    name: ClassVar[str] = "dynamic_friction"
    sigma0_A_per_rev: float = 40.0
    """bristle stiffness [A/rev]: presliding F_S/sigma0 (17 um at the carriage for 40)"""
    damping_ratio: float = 0.8
    """sigma1 = 2*zeta*sqrt(sigma0*J') at rest [-]"""
    damping_decay_rps: float = 0.32
    """omega_d, speed over which the bristle damping fades [rps] (the Stribeck velocity)"""
    RANGES: ClassVar = {"sigma0_A_per_rev": (15.0, 80.0), "damping_ratio": (0.3, 1.5)}
    LIMITS: ClassVar = {
        "sigma0_A_per_rev": (1.0, 1000.0),
        "damping_ratio": (0.0, 3.0),
        "damping_decay_rps": (0.01, 2.0),
    }


@dataclass(frozen=True)
class PositionFriction(Effect):
    """Rod misalignment: Coulomb and static levels times (1 + p(x)), x the carriage position.
    ``sine``: p = amplitude*sin(2*pi*x/wavelength + phase); ``bump``: p = amplitude*(1 + cos(
    2*pi*(x - center)/width))/2 for |x - center| < width/2, else 0."""

    name: ClassVar[str] = "position_friction"
    shape: str = "sine"
    amplitude: float = 0.22
    """relative change of the levels [-]"""
    wavelength_m: float = 0.10
    phase_rad: float = 0.0
    center_m: float = 0.06
    width_m: float = 0.018
    CHOICES: ClassVar = {"shape": ("sine", "bump")}
    RANGES: ClassVar = {
        "amplitude": (0.15, 0.30),
        "wavelength_m": (0.06, 0.15),
        "phase_rad": (0.0, 2 * math.pi),
        "center_m": (0.01, 0.11),
        "width_m": (0.01, 0.025),
    }
    LIMITS: ClassVar = {
        "amplitude": (-0.9, 2.0),
        "wavelength_m": (0.005, 10.0),
        "phase_rad": (-100.0, 100.0),
        "center_m": (-0.15, 0.15),
        "width_m": (0.001, 0.3),
    }

    @classmethod
    def draw(cls, rng):
        if rng.random() < 0.5:
            return cls(
                shape="sine",
                amplitude=float(rng.uniform(0.15, 0.30)),
                wavelength_m=float(rng.uniform(0.06, 0.15)),
                phase_rad=float(rng.uniform(0, 2 * math.pi)),
            )
        return cls(
            shape="bump",
            amplitude=float(rng.uniform(0.30, 0.60)),
            center_m=float(rng.uniform(0.01, 0.11)),
            width_m=float(rng.uniform(0.01, 0.025)),
        )


@dataclass(frozen=True)
class DirectionAsymmetry(Effect):
    """Coulomb, static and viscous levels ``ratio`` higher in ``direction`` (+1 or -1)."""

    name: ClassVar[str] = "direction_asymmetry"
    ratio: float = 0.18
    """relative increase one way [-]"""
    direction: int = 1
    RANGES: ClassVar = {"ratio": (0.12, 0.25)}
    CHOICES: ClassVar = {"direction": (1, -1)}
    LIMITS: ClassVar = {"ratio": (-0.9, 2.0)}


@dataclass(frozen=True)
class Cogging(Effect):
    """Motor ripple: a torque -amplitude*sin(2*pi*per_rev*theta + phase) [A] at motor angle theta
    [rev] (conservative: the gradient of a periodic potential)."""

    name: ClassVar[str] = "cogging"
    amplitude_A: float = 0.02
    per_rev: int = 8
    """ripple periods per motor revolution [-]"""
    phase_rad: float = 0.0
    INTEGER: ClassVar = ("per_rev",)
    RANGES: ClassVar = {"amplitude_A": (0.012, 0.03), "per_rev": (6, 16), "phase_rad": (0.0, 2 * math.pi)}
    LIMITS: ClassVar = {"amplitude_A": (0.0, 1.0), "per_rev": (1, 200), "phase_rad": (-100.0, 100.0)}


@dataclass(frozen=True)
class StringCompliance(Effect):
    """Motor (rotor + gears) and carriage as two inertias joined by the string's stiffness and
    damping, set from the coupled mode's frequency and damping ratio. Friction acts on the
    carriage; the encoder sees the motor, the potentiometer the carriage."""

    name: ClassVar[str] = "string_compliance"
    resonance_Hz: float = 38.0
    damping_ratio: float = 0.06
    RANGES: ClassVar = {"resonance_Hz": (30.0, 45.0), "damping_ratio": (0.03, 0.1)}
    LIMITS: ClassVar = {"resonance_Hz": (5.0, 500.0), "damping_ratio": (0.0, 2.0)}


@dataclass(frozen=True)
class Backlash(Effect):
    """Dead zone between motor and drum: no torque passes while the gear is inside its gap."""

    name: ClassVar[str] = "backlash"
    gap_rev: float = 0.02
    """total play at the motor [rev]"""
    RANGES: ClassVar = {"gap_rev": (0.01, 0.03)}
    LIMITS: ClassVar = {"gap_rev": (0.0, 0.5)}


@dataclass(frozen=True)
class CurrentLag(Effect):
    """First-order amplifier: di/dt = (u - i)/tau, limited to +-i_max."""

    name: ClassVar[str] = "current_lag"
    tau_ms: float = 2.0
    RANGES: ClassVar = {"tau_ms": (1.0, 3.0)}
    LIMITS: ClassVar = {"tau_ms": (0.01, 100.0)}


@dataclass(frozen=True)
class VelocitySensing(Effect):
    """The controller sees the encoder: angle quantised to 1/counts rev, velocity by differencing
    over ``diff_ms`` and a first-order filter; the potentiometer adds its noise to x."""

    name: ClassVar[str] = "velocity_sensing"
    counts_per_rev: int = 2000
    diff_ms: float = 1.0
    filter_ms: float = 1.0
    pot_noise_m: float = 3e-4
    """potentiometer noise, one sigma [m]"""
    INTEGER: ClassVar = ("counts_per_rev",)
    RANGES: ClassVar = {"filter_ms": (0.5, 2.0), "pot_noise_m": (2e-4, 5e-4)}
    LIMITS: ClassVar = {
        "counts_per_rev": (4, 1_000_000),
        "diff_ms": (0.1, 3.0),
        "filter_ms": (0.0, 50.0),
        "pot_noise_m": (0.0, 0.01),
    }


@dataclass(frozen=True)
class TimeDelay(Effect):
    """The command reaches the amplifier ``samples`` loop steps (of 1e-4 s) late."""

    name: ClassVar[str] = "time_delay"
    samples: int = 2
    INTEGER: ClassVar = ("samples",)
    RANGES: ClassVar = {"samples": (2, 3)}
    LIMITS: ClassVar = {"samples": (0, 7)}


@dataclass(frozen=True)
class ThermalDrift(Effect):
    """Warm-up from a cold start: F_v(t) = F_v*(1 - fall_per_min)^(t/60 s)."""

    name: ClassVar[str] = "thermal_drift"
    fall_per_min: float = 0.35
    RANGES: ClassVar = {"fall_per_min": (0.2, 0.5)}
    LIMITS: ClassVar = {"fall_per_min": (0.0, 0.95)}


@dataclass(frozen=True)
class Payload(Effect):
    """A tool on the carriage: its mass (and reflected inertia) times ``mass_factor``."""

    name: ClassVar[str] = "payload"
    mass_factor: float = 3.0
    RANGES: ClassVar = {"mass_factor": (2.0, 4.0)}
    LIMITS: ClassVar = {"mass_factor": (0.1, 20.0)}


CATALOGUE: dict[str, type[Effect]] = {
    c.name: c
    for c in (
        DynamicFriction,
        PositionFriction,
        DirectionAsymmetry,
        Cogging,
        StringCompliance,
        Backlash,
        CurrentLag,
        VelocitySensing,
        TimeDelay,
        ThermalDrift,
        Payload,
    )
}
"""every effect by its identifier, in the datasheet's order"""


def make_effect(name: str, **params) -> Effect:
    """An effect by its identifier; unknown names and parameters get a clear error."""
    cls = CATALOGUE.get(name)
    if cls is None:
        raise ParameterError(f"unknown effect {name!r}; choose one of {', '.join(CATALOGUE)}")
    known = {f.name for f in fields(cls)}
    bad = set(params) - known
    if bad:
        raise ParameterError(
            f"effect {name} has no parameter {', '.join(sorted(bad))}; it has {', '.join(sorted(known))}"
        )
    for k, v in params.items():
        if k in cls.INTEGER and isinstance(v, float) and v == int(v):
            params[k] = int(v)
    return cls(**params)


def parse_effect(spec: str) -> Effect:
    """``NAME[:key=value,...]`` (the ``--effect`` option) -> an effect."""
    name, _, rest = spec.partition(":")
    params: dict[str, object] = {}
    for item in filter(None, rest.split(",")):
        key, eq, value = item.partition("=")
        if not eq:
            raise ParameterError(f"--effect {spec!r}: expected key=value, got {item!r}")
        try:
            params[key.strip()] = int(value) if value.strip().lstrip("+-").isdigit() else float(value)
        except ValueError:
            params[key.strip()] = value.strip()
    return make_effect(name.strip(), **params)
