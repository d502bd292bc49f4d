"""The stand-in rig: one unit (its own J', friction; a few per cent off the datasheet, drawn
from a seed), a set of effects, and the logger's noise. :meth:`Standin.kernel` turns it into
the vectors of :func:`stribeck.core.standin.kernel.standin_block`."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from stribeck.core.errors import ParameterError
from stribeck.core.friction import Tustin
from stribeck.core.params import NOMINAL_FRICTION, NOMINAL_RIG, RigParams
from stribeck.core.standin import kernel as K
from stribeck.core.standin.effects import (
    CATALOGUE,
    Backlash,
    Cogging,
    CurrentLag,
    DirectionAsymmetry,
    DynamicFriction,
    Effect,
    PositionFriction,
    StringCompliance,
    ThermalDrift,
    TimeDelay,
    VelocitySensing,
)


@dataclass(frozen=True)
class LoggerNoise:
    """Noise of the recording channels, one sigma (``shared/RIG.md``); never seen by the
    controller (the datasheet: the sign neuron would turn it into a dither)."""

    omega_rps: float = 0.005
    x_m: float = 1e-4
    i_A: float = 2e-3


NO_NOISE = LoggerNoise(0.0, 0.0, 0.0)


@dataclass(frozen=True)
class UnitSpread:
    """How far a real unit's J', F_S, F_C, omega_s, F_v are from the datasheet: independent
    relative deviations, Gaussian with ``sigma``, cut at ``limit`` (a few per cent)."""

    sigma: float = 0.02
    limit: float = 0.05

    def draw(self, rng: np.random.Generator) -> dict[str, float]:
        keys = ("J", "F_S", "F_C", "omega_s", "F_v")
        return {k: 1.0 + float(np.clip(rng.normal(0.0, self.sigma), -self.limit, self.limit)) for k in keys}


BACKLASH_CONTACT_HZ = 300.0
"""Project's choice: with backlash but no string compliance the gear contact is a stiff spring
whose mode (300 Hz, well above the string's 30-45 Hz) is far out of the probe's band."""
BACKLASH_CONTACT_ZETA = 0.7
SUBSTEP_OMEGA_H = 0.1
"""Project's choice: sub-step so that omega_n*h <= 0.1 for the stiffest mode (LuGre bristles,
string or contact spring); semi-implicit Euler is stable below 2 and accurate below ~0.2."""


@dataclass(frozen=True)
class Standin:
    """A higher-fidelity stand-in for the physical rig."""

    effects: tuple[Effect, ...] = ()
    rig: RigParams = NOMINAL_RIG
    """the unit's own mechanics (payload applied by :meth:`unit_rig`)"""
    friction: Tustin = NOMINAL_FRICTION
    """the unit's own friction curve (direction asymmetry applied by :meth:`kernel`)"""
    noise: LoggerNoise = field(default_factory=LoggerNoise)
    name: str = "standin"

    def __post_init__(self) -> None:
        names = [e.name for e in self.effects]
        if len(set(names)) != len(names):
            raise ParameterError(f"an effect may appear once: {names}")
        object.__setattr__(self, "effects", tuple(sorted(self.effects, key=_datasheet_order)))
        self.kernel()  # validates the combination

    @staticmethod
    def unit(
        effects=(), seed: int | None = None, spread: UnitSpread | None = UnitSpread(), noise=True, name="standin"
    ) -> Standin:
        """A unit with its spread drawn from ``seed`` (none when ``spread`` is None)."""
        rig, fr = NOMINAL_RIG, NOMINAL_FRICTION
        if spread is not None:
            f = spread.draw(np.random.default_rng(seed))
            rig = replace(rig, J_rotor_kgm2=rig.J_rotor_kgm2 * f["J"], J_carriage_kgm2=rig.J_carriage_kgm2 * f["J"])
            fr = Tustin(
                F_S_A=fr.F_S_A * f["F_S"],
                F_C_A=fr.F_C_A * f["F_C"],
                omega_s_rps=fr.omega_s_rps * f["omega_s"],
                F_v_A_per_rps=fr.F_v_A_per_rps * f["F_v"],
            )
        return Standin(tuple(effects), rig, fr, LoggerNoise() if noise else NO_NOISE, name)

    def effect(self, name: str) -> Effect | None:
        return next((e for e in self.effects if e.name == name), None)

    def with_effects(self, effects) -> Standin:
        return replace(self, effects=tuple(effects))

    def unit_rig(self) -> RigParams:
        """The unit's mechanics with a payload on the carriage, if any."""
        p = self.effect("payload")
        if p is None:
            return self.rig
        return replace(self.rig, J_carriage_kgm2=self.rig.J_carriage_kgm2 * p.mass_factor)

    def describe(self) -> dict:
        return {
            "name": self.name,
            "effects": {e.name: e.params() for e in self.effects},
            "unit": {
                "J_prime_A_per_rps2": self.unit_rig().J_prime_A_per_rps2,
                "F_S_A": self.friction.F_S_A,
                "F_C_A": self.friction.F_C_A,
                "omega_s_rps": self.friction.omega_s_rps,
                "F_v_A_per_rps": self.friction.F_v_A_per_rps,
            },
        }

    def kernel(self) -> tuple[np.ndarray, np.ndarray, int, np.ndarray]:
        """(plant, fp, flags, ep) for :func:`stribeck.core.standin.kernel.standin_block`."""
        rig = self.unit_rig()
        dt = rig.dt_s
        plant = np.array([dt, rig.J_prime_A_per_rps2, rig.karnopp_band_rps, rig.stroke_rev])
        fp = self.friction.kernel_params().copy()
        ep = np.zeros(K.N_EP)
        ep[K.E_NSUB], ep[K.E_TRAVEL], ep[K.E_COUNTS], ep[K.E_DIFF_N] = 1.0, rig.travel_m_per_rev, 1.0, 1.0
        flags = 0
        stiff = 0.0  # the stiffest mode [rad/s]
        for setter in _SETTERS:  # in this order: the LuGre check reads the asymmetric levels
            f, w = setter(self, rig, fp, ep)
            flags |= f
            stiff = max(stiff, w)
        for e in self.effects:  # test-only effects outside the catalogue set their own parameters
            if e.name not in CATALOGUE and hasattr(e, "to_kernel"):
                flags |= e.to_kernel(ep, rig)
        ep[K.E_NSUB] = float(max(1, math.ceil(stiff * dt / SUBSTEP_OMEGA_H)))
        return plant, fp, flags, ep

    def initial_state(self, theta_rev: float = 0.0, omega_rps: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """(xs, buf) at rest-like state: motor and carriage at ``theta_rev`` [rev]."""
        xs = np.zeros(K.N_STATE)
        xs[K.X_THETA_M] = xs[K.X_THETA_C] = theta_rev
        xs[K.X_OMEGA_M] = xs[K.X_OMEGA_C] = xs[K.X_OMEGA_F] = xs[K.X_SEEN_PREV] = omega_rps
        buf = np.zeros(K.N_BUF)
        e = self.effect("velocity_sensing")
        if isinstance(e, VelocitySensing):
            buf[K.DELAY_RING :] = math.floor(theta_rev * e.counts_per_rev) / e.counts_per_rev
        return xs, buf


# Each effect's part of Standin.kernel: it writes its parameters into ``ep`` (``fp``: the friction
# levels of both directions) and returns its flag bits and its stiffest mode [rad/s] (0: none).


def _direction_asymmetry(unit: Standin, rig: RigParams, fp: np.ndarray, ep: np.ndarray) -> tuple[int, float]:
    e = unit.effect("direction_asymmetry")
    if isinstance(e, DirectionAsymmetry):
        s = slice(0, 4) if e.direction > 0 else slice(4, 8)
        fp[s] *= np.array([1.0 + e.ratio, 1.0 + e.ratio, 1.0, 1.0 + e.ratio])
    return 0, 0.0


def _dynamic_friction(unit: Standin, rig: RigParams, fp: np.ndarray, ep: np.ndarray) -> tuple[int, float]:
    e = unit.effect("dynamic_friction")
    if not isinstance(e, DynamicFriction):
        return 0, 0.0
    one_mass = unit.effect("string_compliance") is None and unit.effect("backlash") is None
    j_body = rig.J_prime_A_per_rps2 if one_mass else _split(rig)[1]
    sigma1 = 2.0 * e.damping_ratio * math.sqrt(e.sigma0_A_per_rev * j_body)
    ep[K.E_SIGMA0], ep[K.E_SIGMA1], ep[K.E_SIGMA1_DECAY] = e.sigma0_A_per_rev, sigma1, e.damping_decay_rps
    _check_dissipative(sigma1, e.damping_decay_rps, fp)
    return K.F_LUGRE, max(math.sqrt(e.sigma0_A_per_rev / j_body), sigma1 / j_body)


def _position_friction(unit: Standin, rig: RigParams, fp: np.ndarray, ep: np.ndarray) -> tuple[int, float]:
    e = unit.effect("position_friction")
    if not isinstance(e, PositionFriction):
        return 0, 0.0
    ep[K.E_POS_SHAPE] = 0.0 if e.shape == "sine" else 1.0
    ep[K.E_POS_AMP], ep[K.E_POS_WAVE], ep[K.E_POS_PHASE] = e.amplitude, e.wavelength_m, e.phase_rad
    ep[K.E_POS_CENTER], ep[K.E_POS_WIDTH] = e.center_m, e.width_m
    if e.shape == "sine" and e.amplitude >= 1.0:
        raise ParameterError("position_friction: a sine amplitude >= 1 makes the friction levels negative")
    return K.F_POSITION, 0.0


def _cogging(unit: Standin, rig: RigParams, fp: np.ndarray, ep: np.ndarray) -> tuple[int, float]:
    e = unit.effect("cogging")
    if not isinstance(e, Cogging):
        return 0, 0.0
    ep[K.E_COG_AMP], ep[K.E_COG_N], ep[K.E_COG_PHASE] = e.amplitude_A, float(e.per_rev), e.phase_rad
    return K.F_COGGING, 0.0


def _two_mass(unit: Standin, rig: RigParams, fp: np.ndarray, ep: np.ndarray) -> tuple[int, float]:
    """String compliance and backlash: motor and carriage as two masses on a spring (the gear
    contact's, for backlash alone)."""
    sc, bl = unit.effect("string_compliance"), unit.effect("backlash")
    if sc is None and bl is None:
        return 0, 0.0
    flags = K.F_TWO_MASS
    jm, jc = _split(rig)
    mu = jm * jc / (jm + jc)
    if isinstance(sc, StringCompliance):
        f_hz, zeta = sc.resonance_Hz, sc.damping_ratio
    else:
        f_hz, zeta = BACKLASH_CONTACT_HZ, BACKLASH_CONTACT_ZETA
    wr = 2.0 * math.pi * f_hz
    ep[K.E_K], ep[K.E_C], ep[K.E_JM], ep[K.E_JC] = wr * wr * mu, 2.0 * zeta * wr * mu, jm, jc
    if isinstance(bl, Backlash):
        flags |= K.F_BACKLASH
        ep[K.E_HALF_GAP] = 0.5 * bl.gap_rev
    return flags, max(wr, 2.0 * zeta * wr)


def _current_lag(unit: Standin, rig: RigParams, fp: np.ndarray, ep: np.ndarray) -> tuple[int, float]:
    e = unit.effect("current_lag")
    if not isinstance(e, CurrentLag):
        return 0, 0.0
    ep[K.E_LAG_A] = 1.0 - math.exp(-rig.dt_s / (e.tau_ms * 1e-3))
    return K.F_LAG, 0.0


def _velocity_sensing(unit: Standin, rig: RigParams, fp: np.ndarray, ep: np.ndarray) -> tuple[int, float]:
    e = unit.effect("velocity_sensing")
    if not isinstance(e, VelocitySensing):
        return 0, 0.0
    dt = rig.dt_s
    n_diff = max(1, round(e.diff_ms * 1e-3 / dt))
    if n_diff >= K.ENC_RING:
        raise ParameterError(f"velocity_sensing.diff_ms: at most {(K.ENC_RING - 1) * dt * 1e3:.1f} ms")
    ep[K.E_COUNTS], ep[K.E_DIFF_N] = float(e.counts_per_rev), float(n_diff)
    ep[K.E_FILT_A] = 1.0 if e.filter_ms == 0 else 1.0 - math.exp(-dt / (e.filter_ms * 1e-3))
    return K.F_SENSING, 0.0


def _time_delay(unit: Standin, rig: RigParams, fp: np.ndarray, ep: np.ndarray) -> tuple[int, float]:
    e = unit.effect("time_delay")
    if not (isinstance(e, TimeDelay) and e.samples > 0):
        return 0, 0.0
    ep[K.E_DELAY_N] = float(e.samples)
    return K.F_DELAY, 0.0


def _thermal_drift(unit: Standin, rig: RigParams, fp: np.ndarray, ep: np.ndarray) -> tuple[int, float]:
    e = unit.effect("thermal_drift")
    if not isinstance(e, ThermalDrift):
        return 0, 0.0
    ep[K.E_DRIFT_RATE] = math.log(1.0 - e.fall_per_min) / 60.0
    return K.F_DRIFT, 0.0


_SETTERS = (
    _direction_asymmetry,
    _dynamic_friction,
    _position_friction,
    _cogging,
    _two_mass,
    _current_lag,
    _velocity_sensing,
    _time_delay,
    _thermal_drift,
)


def _datasheet_order(e: Effect) -> tuple[int, str]:
    """The datasheet's order; effects outside the catalogue (test-only) come after, by name."""
    order = list(CATALOGUE)
    return (order.index(e.name), "") if e.name in order else (len(order), e.name)


def _split(rig: RigParams) -> tuple[float, float]:
    """(motor side, carriage side) inertia in controller units [A per rps/s]."""
    c = 2.0 * math.pi / rig.k_t_Nm_per_A
    return rig.J_rotor_kgm2 * c, rig.J_carriage_kgm2 * c


def _check_dissipative(sigma1: float, decay_rps: float, fp: np.ndarray) -> None:
    """sigma1(w)*|w| <= 4*g(w) on a dense grid: the LuGre passivity condition."""
    w = np.linspace(1e-6, 20.0, 20001)
    for sl in (slice(0, 4), slice(4, 8)):
        f_s, f_c, w_s, _ = fp[sl]
        g = f_c + (f_s - f_c) * np.exp(-((w / w_s) ** 2))
        if np.any(sigma1 * np.exp(-((w / decay_rps) ** 2)) * w > 4.0 * g):
            raise ParameterError(
                "dynamic_friction: this damping would make LuGre inject energy (sigma1(w)*|w| > 4*g(w)); "
                "lower damping_ratio or damping_decay_rps"
            )
