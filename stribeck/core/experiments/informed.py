"""Compensation from the diagnosis (controller id ``nfl_informed``, a row of ``stribeck compare``): the NFL
with what the gap diagnosis of a recording of the rig found and fitted.

- **the network re-trained on the rig as recorded**: Levenberg-Marquardt on the static curve
  the diagnosis re-identified from the recording (with the found effects taken out of it,
  ``closed_loop.nominal_with_effects``), sampled at the identification's 136 speeds;
- **J_hat** from a found ``payload`` (the fitted J');
- **feed-forward** [A] for what the diagnosis found (``found_effects``, with the parameters
  they were found with, and nothing else): the cogging ripple A sin(2 pi n theta +
  phase) at the measured motor angle (``LoopConfig.cogging_ff``, added to F_hat in the compiled
  loops); along the reference (omega_d, theta_d, x_d = theta_d * travel), the direction offset
  (the fitted levels of each direction against the symmetric curve the network learns; the
  nominal fit's constant offset when no asymmetry is found) and the position-dependent friction
  levels p(x_d) (F_C + (F_S - F_C) exp(-(omega_d/omega_s)^2)) sgn(omega_d).

The feed-forward along the reference reaches the NFL's command through the reference's
acceleration channel: a tabulated reference whose d omega_d/dt carries u_ff / J_hat, so u =
J_hat (d omega_d/dt + kv e + kp e_theta) + F_hat + u_ff exactly, before the clamp. The ripple
cannot go that way: along the reference's angle it lands out of phase (on ``lab-rig`` the NFL's
position error is 0.03-0.04 rev RMS, a third of a period at 8 ripples/rev). Found effects
without a feed-forward here (delay, lag, sensing, string, backlash, drift, bristles) are listed
in ``ignored``, and :meth:`Informed.not_compensated` says why (``NOT_FED_FORWARD``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from stribeck.core.friction import Tustin
from stribeck.core.params import NOMINAL_RIG, NetworkWeights
from stribeck.core.reference import Table

FEED_FORWARD = ("cogging", "direction_asymmetry", "position_friction", "payload")
"""the found effects this compensation feeds forward (payload: as J_hat)"""
NOT_FED_FORWARD = {
    "dynamic_friction": "the bristles' state is not measured; the network carries the static curve",
    "string_compliance": "a resonance needs a notch or an observer, not a feed-forward",
    "backlash": "a play needs the carriage's position to invert it",
    "current_lag": "the amplifier's own loop; the speed loop's gains carry it",
    "velocity_sensing": "it is in the measurement, not in the drive",
    "time_delay": "a delay needs a predictor, not a feed-forward",
    "thermal_drift": "a drifting curve is nfl_adaptive's work",
}
"""why each other found effect is not compensated, as the panel and the compensation say it"""


def not_compensated(names) -> dict[str, str]:
    """Why each of ``names`` (found effects without a feed-forward) is not compensated."""
    return {n: NOT_FED_FORWARD.get(n, "no feed-forward for it") for n in names}


@dataclass(frozen=True)
class Informed:
    weights: NetworkWeights
    """the network re-trained on the recorded rig's static curve"""
    J_hat_A_per_rps2: float
    """the NFL's inertia estimate [A per rps/s]"""
    curve: Tustin
    """the symmetric static curve the network was trained on"""
    offset_A: float = 0.0
    """a constant current fed forward [A] (the nominal fit's offset, when no asymmetry is found)"""
    effects: dict = field(default_factory=dict)
    """found effect -> its fitted parameters, for those fed forward"""
    ignored: tuple[str, ...] = ()
    """found effects with no feed-forward here"""

    @property
    def cogging_ff(self) -> tuple[float, float, float]:
        """(amplitude [A], per rev, phase [rad]) of the ripple fed forward at the measured angle"""
        e = self.effects.get("cogging")
        return (0.0, 0.0, 0.0) if not e else (float(e["amplitude_A"]), float(e["per_rev"]), float(e["phase_rad"]))

    def feed_forward_A(self, omega_rps: np.ndarray, theta_rev: np.ndarray) -> np.ndarray:
        """The feed-forward current [A] along the reference, at velocity ``omega_rps`` [rps] and angle
        ``theta_rev`` [rev] (the ripple apart: :attr:`cogging_ff`)."""
        w, th = np.asarray(omega_rps, float), np.asarray(theta_rev, float)
        c = self.curve
        s = np.exp(-((w / c.omega_s_rps) ** 2))
        level = np.sign(w) * (c.F_C_A + (c.F_S_A - c.F_C_A) * s)  # Coulomb + Stribeck, signed [A]
        u = np.full_like(w, self.offset_A)
        e = self.effects.get("direction_asymmetry")
        if e:
            up, down = w > 0, w < 0
            st = (c.F_S_A - c.F_C_A) * s
            strong = 1.0 + e["ratio"]
            st_up, st_down = (st * strong, st) if e["direction"] > 0 else (st, st * strong)
            f_up = e["F_C_plus_A"] + st_up + e["F_v_plus_A_per_rps"] * w
            f_down = -(e["F_C_minus_A"] + st_down) + e["F_v_minus_A_per_rps"] * w
            sym = level + c.F_v_A_per_rps * w
            u += np.where(up, f_up - sym, 0.0) + np.where(down, f_down - sym, 0.0)
        e = self.effects.get("position_friction")
        if e:
            x = th * NOMINAL_RIG.travel_m_per_rev
            if e.get("shape", "sine") == "sine":
                p = e["amplitude"] * np.sin(2 * np.pi * x / e["wavelength_m"] + e["phase_rad"])
            else:
                d = x - e["center_m"]
                p = np.where(
                    np.abs(d) < e["width_m"] / 2, e["amplitude"] * 0.5 * (1 + np.cos(2 * np.pi * d / e["width_m"])), 0.0
                )
            u += p * level
        return u

    def reference(self, reference, duration_s: float, dt_s: float = NOMINAL_RIG.dt_s) -> Table:
        """``reference`` tabulated at ``dt_s`` [s] for ``duration_s`` [s] with the feed-forward
        in its acceleration channel (u_ff / J_hat [rps/s])."""
        t = np.arange(math.ceil(duration_s / dt_s) + 1) * dt_s
        w, dw, th = reference.sample(t)
        dw = dw + self.feed_forward_A(w, th) / self.J_hat_A_per_rps2
        period = getattr(reference, "period_s", None)
        return Table(np.array([w, dw, th]), dt_s, "informed", period)

    def live_reference(self, reference, dt_s: float = NOMINAL_RIG.dt_s) -> Table | None:
        """For the live loop, which tracks for as long as it is told: one period of a periodic
        ``reference`` (the paper's, a sine) with the feed-forward in it, repeating; None for a
        reference without a period (constant, step): the live ``nfl_informed`` then feeds forward
        the ripple alone, with the re-trained network and J_hat."""
        period = getattr(reference, "period_s", None)
        if period is None:
            return None
        n = max(1, round(period / dt_s))
        t = np.arange(n) * dt_s
        w, dw, th = reference.sample(t)
        dw = dw + self.feed_forward_A(w, th) / self.J_hat_A_per_rps2
        return Table(np.array([w, dw, th]), dt_s, "informed", period, repeats=True)

    @classmethod
    def from_json(cls, doc: dict) -> Informed:
        """The inverse of :meth:`to_json` (what the API and the loop process pass on); core's
        ParameterError where a value is missing or out of place."""
        from stribeck.core.errors import ParameterError
        from stribeck.core.network.model import make_weights

        try:
            c = doc["curve"]
            curve = Tustin(
                F_S_A=float(c["F_S_A"]),
                F_C_A=float(c["F_C_A"]),
                omega_s_rps=float(c["omega_s_rps"]),
                F_v_A_per_rps=float(c["F_v_A_per_rps"]),
            )
            J_hat = float(doc["J_hat_A_per_rps2"])
            offset = float(doc.get("offset_A", 0.0))
            weights = make_weights(doc["W1"], doc["W2"], doc.get("mask"))
            effects = {str(k): dict(v) for k, v in (doc.get("feed_forward") or {}).items()}
            ignored = tuple(str(n) for n in doc.get("ignored") or ())
        except (KeyError, TypeError, ValueError) as exc:
            raise ParameterError(f"a compensation from a diagnosis needs {exc}") from None
        if not (math.isfinite(J_hat) and J_hat > 0.0):
            raise ParameterError(f"J_hat_A_per_rps2 must be finite and > 0, got {J_hat!r}")
        if not (math.isfinite(offset) and abs(offset) <= NOMINAL_RIG.i_max_A):
            raise ParameterError(f"offset_A must be finite, |offset_A| <= {NOMINAL_RIG.i_max_A} A, got {offset!r}")
        unknown = set(effects) - set(FEED_FORWARD)
        if unknown:
            raise ParameterError(f"no feed-forward for {', '.join(sorted(unknown))}; it has {', '.join(FEED_FORWARD)}")
        inf = cls(weights, J_hat, curve, offset, effects, ignored)
        try:  # every fitted parameter the feed-forward reads is there and finite
            probe = np.linspace(-15.0, 15.0, 61)
            ok = np.isfinite(inf.feed_forward_A(probe, probe)).all() and np.isfinite(inf.cogging_ff).all()
        except (KeyError, TypeError, ValueError) as exc:
            raise ParameterError(f"a feed-forward's fitted parameters are incomplete: {exc}") from None
        if not ok:
            raise ParameterError("a feed-forward's fitted parameters must be finite")
        return inf

    def not_compensated(self) -> dict[str, str]:
        """Each found effect without a feed-forward, and why."""
        return not_compensated(self.ignored)

    def to_json(self) -> dict:
        from stribeck.core.network.model import weights_to_json

        c = self.curve
        return {
            "J_hat_A_per_rps2": self.J_hat_A_per_rps2,
            "curve": {
                "F_S_A": c.F_S_A,
                "F_C_A": c.F_C_A,
                "omega_s_rps": c.omega_s_rps,
                "F_v_A_per_rps": c.F_v_A_per_rps,
            },
            "offset_A": self.offset_A,
            "feed_forward": self.effects,
            "ignored": list(self.ignored),
            **weights_to_json(self.weights),
            "mask": self.weights.mask.astype(int).tolist(),
        }


def informed_from_diagnosis(doc: dict) -> Informed:
    """The ``nfl_informed`` settings from a diagnosis (the JSON of ``stribeck diagnose``)."""
    from stribeck.core.experiments.identify import speeds
    from stribeck.core.experiments.train import train
    from stribeck.core.network.lm import TrainingData

    found = list(doc.get("found") or [])
    cl = doc.get("closed_loop") or {}
    nom = cl.get("nominal_with_effects") if found and cl.get("nominal_with_effects") else doc["nominal"]["refit"]
    curve = Tustin.physical(nom["F_S_A"], nom["F_C_A"], nom["omega_s_rps"], nom["F_v_A_per_rps"])
    w = np.concatenate([speeds(), -speeds()])
    weights = train(TrainingData(w, curve.force_A(w)), baselines=False).lm.weights
    # the found effects with the parameters they were found with, and nothing else
    params = {e["name"]: e["params"] for e in doc.get("found_effects") or []}
    named = [n for n in found if n in params]
    fed = {n: params[n] for n in named if n in FEED_FORWARD}
    J_hat = NOMINAL_RIG.J_prime_A_per_rps2
    if "payload" in fed:
        J_hat = float(fed["payload"]["J_prime_A_per_rps2"])
    offset = 0.0 if "direction_asymmetry" in fed else float(nom.get("offset_A", 0.0))
    return Informed(
        weights=weights,
        J_hat_A_per_rps2=J_hat,
        curve=curve,
        offset_A=offset,
        effects=fed,
        ignored=tuple(n for n in named if n not in FEED_FORWARD),
    )
