"""Step 5, in closed loop: re-simulate the recording's protocol (its controller, gains and
reference as the datasheet fixes them) with the re-identified nominal model, and with the
found effects added, and compare the velocity traces with the recording's."""

from __future__ import annotations

import numpy as np

from stribeck.core.diagnosis.candidates import Fitted
from stribeck.core.diagnosis.data import Recording, replace_u
from stribeck.core.diagnosis.nominal import NominalFit
from stribeck.core.errors import ParameterError
from stribeck.core.friction import Tustin
from stribeck.core.standin import NO_NOISE, Standin, make_effect
from stribeck.core.standin.effects import CATALOGUE
from stribeck.core.trace import Trace

_KEYS = {
    "dynamic_friction": ("sigma0_A_per_rev",),
    "position_friction": ("shape", "amplitude", "wavelength_m", "phase_rad", "center_m", "width_m"),
    "direction_asymmetry": ("ratio", "direction"),
    "cogging": ("amplitude_A", "per_rev", "phase_rad"),
    "string_compliance": ("resonance_Hz", "damping_ratio"),
    "backlash": ("gap_rev",),
    "current_lag": ("tau_ms",),
    "velocity_sensing": ("filter_ms",),
    "time_delay": ("samples",),
    "thermal_drift": ("fall_per_min",),
    "payload": ("mass_factor",),
}


def as_effect(f: Fitted):
    """The catalogue effect a fitted candidate stands for, its parameters clipped to what the
    model accepts (None if they make no sense)."""
    cls = CATALOGUE[f.name]
    kw = {}
    for k in _KEYS[f.name]:
        if k not in f.params or f.params[k] is None:
            continue
        v = f.params[k]
        if isinstance(v, int | float) and not isinstance(v, bool) and k in cls.LIMITS:
            lo, hi = cls.LIMITS[k]
            v = int(np.clip(v, lo, hi)) if k in cls.INTEGER else float(np.clip(v, lo, hi))
        kw[k] = v
    try:
        return make_effect(f.name, **kw)
    except ParameterError:
        return None


def found_entries(found: list, u_gap) -> list[dict]:
    """The found effects as every consumer reads them (the JSON's ``found_effects``): each one's
    fitted parameters, the shrink of the common gap once it is added (``u_gap(u_hat)``), and the
    catalogue effect it stands for (``rig_effect``, the rig patch; None where none fits)."""
    out = []
    for f, _, _ in found:
        e = as_effect(f)
        out.append({"name": f.name, "channel": f.channel, "params": f.params, "heldout_shrink": u_gap(f.u_hat),
                    "rig_effect": None if e is None else e.params()})  # fmt: skip
    return out


def nominal_unit(nom: NominalFit, effects=()) -> Standin:
    """A model unit (no logger noise) with the re-identified friction curve (kept physical:
    F_S > F_C > 0, F_v >= 0), the datasheet's mechanics and ``effects``."""
    fr = Tustin.physical(nom.F_S_A, nom.F_C_A, nom.omega_s_rps, nom.F_v_A_per_rps)
    return Standin(effects=tuple(effects), friction=fr, noise=NO_NOISE, name="model")


def nrmse(a: np.ndarray, b: np.ndarray) -> float:
    n = min(len(a), len(b))
    return float(np.sqrt(np.mean((a[:n] - b[:n]) ** 2)) / max(np.sqrt(np.mean(b[:n] ** 2)), 1e-12))


def nominal_with(rec: Recording, found: list[Fitted]) -> NominalFit:
    """The nominal model re-identified with the found effects taken out of the data (what the
    friction curve is once the effect carries its own part)."""
    from stribeck.core.diagnosis.nominal import fit_nominal

    u = rec.u.copy()
    omega = None
    for f in found:
        if f.extra.get("correction") is not None:
            u = u - f.extra["correction"]
        if f.extra.get("omega_from_theta") is not None:
            omega = f.extra["omega_from_theta"]
    return fit_nominal(replace_u(rec, u), rec.fit, omega=omega)


def closed_loop_check(rec: Recording, nom: NominalFit, found: list[Fitted], before: Trace | None = None) -> dict:
    """Velocity NRMSE of the protocol re-simulated (noise-free) with the nominal model
    (``before``, if already run) and with the found effects."""
    from stribeck.core.recording.record import record

    effects = [e for e in (as_effect(f) for f in found) if e is not None]
    if before is None:
        before = record(rec.protocol, nominal_unit(nom), rate_hz=rec.rate_hz)
    nom_after = nominal_with(rec, found) if found else nom
    try:
        after_unit = nominal_unit(nom_after, effects)
    except ParameterError:
        after_unit, effects = nominal_unit(nom), []
    after = record(rec.protocol, after_unit, rate_hz=rec.rate_hz)
    return {
        "protocol": rec.protocol,
        "nrmse_before": nrmse(before["omega"], rec.omega),
        "nrmse_after": nrmse(after["omega"], rec.omega),
        "effects": {e.name: e.params() for e in effects},
        "nominal_with_effects": nom_after.to_json(),
        "omega_sim_before": before["omega"],
        "omega_sim_after": after["omega"],
    }
