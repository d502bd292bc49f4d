"""The rig's datasheet (``shared/RIG.md``) as frozen dataclasses: the one place for its values.

Every number the project uses about the rig, its controllers and its experiments lives here.
Values the datasheet does not fix are the project's choices; each says why next to it.
A variant (a payload change, a stand-in unit) is ``dataclasses.replace(NOMINAL_RIG, ...)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from stribeck.core.control.gains import LuGreGains, NFLAdaptiveGains, NFLGains, PIDGains, PIGains
from stribeck.core.errors import ParameterError
from stribeck.core.friction import Tustin

W1_LIMIT_PER_RPS = 1e7
"""|W1| bound of a live network weight [1/rps]"""
W2_LIMIT_A = 1e3
"""|W2| bound of a live network weight [A]"""


@dataclass(frozen=True)
class RigParams:
    """Mechanics, drive and simulation settings of the nominal rig."""

    k_t_Nm_per_A: float = 0.05
    """motor torque constant [N*m/A]"""
    J_rotor_kgm2: float = 0.5e-7
    """rotor + gears inertia at the motor shaft [kg*m^2]"""
    J_carriage_kgm2: float = 3.5e-7
    """carriage inertia reflected to the motor shaft [kg*m^2]"""
    gear_ratio: float = 6.0
    """motor : drum [-]"""
    drum_radius_m: float = 0.006
    """[m]"""
    carriage_mass_kg: float = 0.35
    """[kg]"""
    stroke_m: float = 0.15
    """hard end stops at +-stroke [m]"""
    i_max_A: float = 1.5
    """amplifier current limit [A]"""
    dt_s: float = 1e-4
    """fixed step of plant and controller [s] (10 kHz)"""
    karnopp_band_rps: float = 1e-3
    """Karnopp zero-velocity band [rps]"""

    @property
    def J_kgm2(self) -> float:
        """total inertia at the motor shaft [kg*m^2]"""
        return self.J_rotor_kgm2 + self.J_carriage_kgm2

    @property
    def J_prime_A_per_rps2(self) -> float:
        """inertia in controller units, J*2*pi/k_t [A per rps/s] (5.03e-5 nominal)"""
        return self.J_kgm2 * 2.0 * math.pi / self.k_t_Nm_per_A

    @property
    def travel_m_per_rev(self) -> float:
        """carriage travel per motor revolution, 2*pi*r_d/n_g [m/rev]"""
        return 2.0 * math.pi * self.drum_radius_m / self.gear_ratio

    @property
    def stroke_rev(self) -> float:
        """end stop position in motor revolutions [rev] (23.9 nominal)"""
        return self.stroke_m / self.travel_m_per_rev


NOMINAL_RIG = RigParams()

NOMINAL_FRICTION = Tustin(F_S_A=0.110, F_C_A=0.092, omega_s_rps=0.32, F_v_A_per_rps=0.00123)
"""the "sim" friction model, values read off the paper's network (eq. 3.8)"""

GAIN_SETS: dict[str, dict[str, object]] = {
    "sim": {
        "pid": PIDGains(kp=0.01, ki=0.07, kd=0.005, n=100.0),
        "nfl": NFLGains(kp=1000.0, kv=500.0),
        "nfl_adaptive": NFLAdaptiveGains(kp=1000.0, kv=500.0),
        "lugre": LuGreGains(kp=1000.0, kv=500.0),
    },
    "exp": {
        "pid": PIDGains(kp=0.005, ki=0.04, kd=0.001, n=100.0),
        "nfl": NFLGains(kp=600.0, kv=250.0),
        "nfl_adaptive": NFLAdaptiveGains(kp=600.0, kv=250.0),
        "lugre": LuGreGains(kp=600.0, kv=250.0),
    },
}
"""the paper's simulation and experiment gains (parameter sets ``paper-sim`` and ``paper-exp``);
``nfl_adaptive`` and ``lugre`` (beyond the paper) take the NFL's outer loop of the same set, and
``lugre`` the datasheet's friction curve and the stand-in's default bristles (sigma0 = 40 A/rev,
sigma1 = 2*0.8*sqrt(sigma0*J')) until the identification and the presliding test give its own"""


@dataclass(frozen=True)
class AdaptationSettings:
    """Adaptation of ``nfl_adaptive`` (:mod:`stribeck.core.control.adaptive`): RLS on the output weights W2."""

    enabled: bool = True
    """adapt while tracking; off: the adapted weights stay as they are"""
    forgetting: float = 0.99999
    """forgetting factor lambda, 0 < lambda <= 1 [-]: a memory of about dt/(1 - lambda) = 10 s.
    Project's choice: measured on the lab-rig stand-in (README)"""
    W2_min_A: tuple[float, float, float] = (-0.2, 0.0, 0.0)
    """lower bounds of the adapted W2 [A]: Stribeck, viscous, sign neuron"""
    W2_max_A: tuple[float, float, float] = (0.2, 10.0, 0.5)
    """upper bounds [A] (the viscous neuron's 10 A is F_v up to 0.006 A/rps with W1 = 6e-4)"""
    deadband_rps: float = 0.1
    """no adaptation while |omega| < this [rps] (and for 3 filter time constants after)"""
    filter_s: float = 0.005
    """time constant of the regression's filters [s]"""
    P0: float = 0.01
    """covariance after a reset, times the identity, in the fit's scaled weights (each neuron's
    share of F_hat at 10 rps) [A^2]: about 0.1 A of doubt in each share. Project's choice: a P0
    of 1 let the first cycle's few samples throw the weights about (2.6 rps on lab-rig, exp)"""
    P_max: float = 1.0
    """the covariance stops forgetting once its trace reaches this [A^2] (no wind-up in the
    directions the motion does not excite: the Stribeck and sign neurons look alike above 1 rps)"""

    def __post_init__(self) -> None:
        nums = {k: getattr(self, k) for k in ("forgetting", "deadband_rps", "filter_s", "P0", "P_max")}
        for k, v in {**nums, **{f"W2_min_A[{i}]": v for i, v in enumerate(self.W2_min_A)}}.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ParameterError(f"adaptation {k} must be a finite number, got {v!r}")
        for i, v in enumerate(self.W2_max_A):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ParameterError(f"adaptation W2_max_A[{i}] must be a finite number, got {v!r}")
        if not 0.0 < self.forgetting <= 1.0:
            raise ParameterError(f"adaptation forgetting must be in (0, 1], got {self.forgetting}")
        if len(self.W2_min_A) != 3 or len(self.W2_max_A) != 3:
            raise ParameterError("adaptation W2_min_A and W2_max_A have three values each")
        for i, (lo, hi) in enumerate(zip(self.W2_min_A, self.W2_max_A, strict=True)):
            if not -W2_LIMIT_A <= lo <= hi <= W2_LIMIT_A:
                raise ParameterError(
                    f"adaptation bounds of W2[{i}]: need -{W2_LIMIT_A:g} <= min <= max <= {W2_LIMIT_A:g}, "
                    f"got [{lo}, {hi}]"
                )
        if self.deadband_rps < 0.0 or self.filter_s <= 0.0 or self.P0 <= 0.0 or self.P_max < self.P0:
            raise ParameterError("adaptation needs deadband_rps >= 0, filter_s > 0, P0 > 0, P_max >= P0")


ADAPTATION = AdaptationSettings()

IDENTIFY_PI_GAINS = PIGains(kp=0.1, ki=5.0)
"""Project's choice. kp = 0.1 A/rps is twice the steepest negative slope of the Stribeck curve
(about 0.05 A/rps near 0.23 rps), so slow holds do not stick-slip; and the discrete loop stays
stable on the motor's own inertia, which is what the PI acts on above the string's mode on a
rig whose string gives (two inertias: RIG.md's J_rotor, an eighth of J'): kp*dt/J_rotor = 1.6
(limit 2), kp*dt/J' = 0.2. ki/kp = 50 rad/s settles a hold in about 0.1 s. (kp = 0.2, the first
choice, made kp*dt/J_rotor = 3.2: the holds of `string_compliance` oscillated at the clamp, the
pairs came out as zeros, and the network trained on them tripped on overspeed. kp = 0.06 keeps
the string stable too but lets the nominal rig's holds at 0.05 rps stick-slip.)"""


@dataclass(frozen=True)
class NetworkWeights:
    """Weights of the dedicated friction network (Fig. 2). Rows: Stribeck, viscous, sign
    neuron; columns: inputs omega_k, omega_{k-1} [rps]. Output in [A]."""

    W1: np.ndarray
    """3x2 input weights [1/rps]"""
    W2: np.ndarray
    """3 output weights [A]"""
    mask: np.ndarray = field(default_factory=lambda: PAPER_MASK.copy())
    """3x2 of 0/1: which input weights exist (the pruning)"""


PAPER_MASK = np.array([[1.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
"""Fig. 2: Stribeck and viscous neurons read omega_k, the sign neuron omega_{k-1}"""

PAPER_W1 = np.array([[3.12, 0.0], [0.0006, 0.0], [0.0, 11308.0]])
PAPER_W2 = np.array([-0.018, 2.05, 0.11])
"""eq. (3.8)"""


@dataclass(frozen=True)
class IdentifyPlan:
    """The identification sweep (constant-velocity holds) and the stiction ramps."""

    n_speeds: int = 68
    """speeds per direction: 68 x 2 = 136 pairs"""
    speed_min_rps: float = 0.05
    speed_max_rps: float = 15.0
    hold_max_s: float = 2.0
    """Project's choice: long enough for the PI to settle and average (>= 1 s at low speed)."""
    hold_travel_rev: float = 17.0
    """Project's choice: one hold moves at most this far [rev] (0.107 m), so an alternating
    +/- pair never leaves the +-23.9 rev stroke."""
    settle_fraction: float = 0.5
    """the first half of a hold is the transient; the current is averaged over the rest"""
    rest_s: float = 0.2
    """zero current between ramps, so the carriage is at rest before each one [s]"""
    ramp_rate_A_per_s: float = 0.05
    """stiction ramp slope [A/s]: 5e-6 A per step, the breakaway resolution"""
    motion_threshold_rps: float = 0.0
    """the ramp has broken away at the first sample whose |omega| exceeds this [rps]: on the
    nominal rig any motion (inside the Karnopp band a breakaway starts at ~1e-5 rps)"""
    ramp_max_s: float = 5.0
    """a ramp that has not broken away by then (0.25 A) gives up [s]"""


IDENTIFY_PLAN = IdentifyPlan()

TRACK_AMPLITUDE_RPS = 12.0
TRACK_FREQUENCY_RAD_S = 2.5
TRACK_CYCLES = 20


@dataclass(frozen=True)
class TripLimits:
    """Protective trips of the server's loop: each is a safe stop (current zero, mode idle)."""

    overspeed_rps: float = 30.0
    """|omega| above this trips at once [rps]"""
    following_error_rps: float = 8.0
    """|omega_ref - omega| above this ... [rps]"""
    following_error_s: float = 0.5
    """... for longer than this trips [s]"""
    saturation_s: float = 2.0
    """current at the clamp for longer than this trips [s]"""
    travel_limit_m: float = 0.14
    """soft travel limit, |x| beyond it trips [m]; the hard stops are at +-0.15 m"""


TRIP_LIMITS = TripLimits()


@dataclass(frozen=True)
class HomeParams:
    """`home`: a P position loop around the PI velocity loop, slow and gentle."""

    speed_rps: float = 2.0
    """largest homing velocity [rps]"""
    gain_per_s: float = 2.0
    """omega_ref = -gain * theta, limited to speed [1/s]"""
    done_rev: float = 0.01
    """home when |theta| is below this [rev] (63 um at the carriage)"""


HOME = HomeParams()
