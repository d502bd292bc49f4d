"""The rack-and-pinion data set diagnosed: one stroke with a load cell (KonradMnich/
friction-identification). The load-cell force aligned to the servo's speed gives the mass,
Coulomb and viscous friction, and the remainder what they leave. The data's layout is
described in ``shared/data/real/rack_pinion_mnich/README.md``."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from scipy import signal

from stribeck.core.diagnosis.nominal import lstsq
from stribeck.core.diagnosis.realdata.table import LAGS_MS, named_remainder, read_table
from stribeck.core.diagnosis.remainder import lagged

RACK_MASS_KG = 24.7  # the repository's reduced moving mass
RACK_SHIFT_S = 0.004  # the repository's alignment of the NI logger to the servo log


RACK_SEGMENT_S = 0.05
"""the single stroke's fitting and held-out parts alternate in segments of this length [s]"""


def rack_remainder(t, v, acc, force, fit: dict, v_min_m_per_s: float) -> dict:
    """What ``F = m a + Fc + Fv v`` (``fit``, mass free) leaves in the stroke's force over
    ``v > v_min_m_per_s``: the remainder's library (speed powers, low-speed terms, jerk, lagged
    acceleration and speed, time), each with its part along the refit's own columns taken out,
    fitted on alternate RACK_SEGMENT_S segments, scored on the others. In one stroke position,
    time and speed map onto each other: a speed term here may be a position or time effect."""
    dt = float(np.mean(np.diff(t)))
    r = force - (fit["m_kg"] * acc + fit["Fc_N"] + fit["Fv_Nspm"] * v)
    moving = v > v_min_m_per_s
    lib = [
        ("v*|v|", "speed", "N per (m/s)^2 (a drag growing with the square of the speed)", v * np.abs(v)),
        ("v^3", "speed", "N per (m/s)^3", v**3),
        ("sqrt|v|", "speed", "N per sqrt(m/s)", np.sqrt(np.abs(v))),
        ("exp(-v/0.05 m/s)", "speed", "N at low speed (falling over 0.05 m/s)", np.exp(-np.abs(v) / 0.05)),
        ("exp(-v/0.2 m/s)", "speed", "N at low speed (falling over 0.2 m/s)", np.exp(-np.abs(v) / 0.2)),
        ("jerk", "acceleration", "kg s (force leading the acceleration: compliance)", np.gradient(acc, dt)),
        ("t", "time", "N per s", t - t[0]),
    ]
    for lag in LAGS_MS:
        n = max(1, round(lag * 1e-3 / dt))
        lib += [(f"a(t-{lag} ms)", "acceleration", f"kg, {lag} ms late", lagged(acc, n)),
                (f"v(t-{lag} ms)", "speed", f"N s/m, {lag} ms late", lagged(v, n))]  # fmt: skip
    part = np.floor((t - t[0]) / RACK_SEGMENT_S).astype(int) % 2 == 0
    # each term as it adds to the refit, not beside it: its part along 1, v and a (on the fitting
    # samples) is taken out, as the refit would take it up (Frisch-Waugh)
    B = np.column_stack([np.ones_like(v), v, acc])
    fit_part = moving & part
    lib = [(n, var, u, c - B @ np.linalg.lstsq(B[fit_part], c[fit_part], rcond=None)[0]) for n, var, u, c in lib]
    out = named_remainder(lib, r, fit_part, moving & ~part, "N")
    out["choice"] = (
        f"OMP (scikit-learn) on alternate {1e3 * RACK_SEGMENT_S:g} ms segments of the stroke, the number of terms "
        "on the others; the force and speed low-passed at 30 Hz as the fit"
    )
    return out


RACK_REFERENCE_FIGURES = {
    "m_kg": RACK_MASS_KG,
    "dry_N": 10.0,
    "viscous_Nspm": 67.44,
    "peak_N": 29.63,
    "v_stribeck_m_per_s": 0.01352,
    "model": "F = c1 + c2*v + v*(c3-c1)*e/c4*exp(-v/c4) (author's fit, coeffs_for_friction_model.mat)",
}
"""the author's own figures, for comparison"""
RACK_CANNOT_SAY = (
    {"what": "direction asymmetry", "why": "one stroke in one direction"},
    {"what": "run-to-run scatter", "why": "a single recording"},
    {"what": "reversals, presliding and dynamic friction", "why": "no reversal"},
    {
        "what": "Stribeck curve and stiction",
        "why": "velocity passes 0..0.05 m/s in about 17 ms at 3 m/s^2, inside the 30 Hz filter and "
        "the load-cell oscillation; the author's v_s = 0.0135 m/s rests on a few samples",
    },
    {
        "what": "position-dependent friction",
        "why": "in one stroke position, velocity and time map one-to-one onto each other",
    },
    {
        "what": "mass independent of friction",
        "why": "m is separated only by the sign change of a between the two ramps of one stroke",
    },
    {"what": "thermal drift", "why": "0.5 s of data"},
)
"""what one stroke cannot tell, and why"""


def _stroke(folder: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The stroke's time [s], speed [m/s], acceleration [m/s^2] and force [N]: the load cell's
    force shifted by RACK_SHIFT_S onto the servo's clock, both low-passed at 30 Hz (2nd order,
    zero phase)."""
    ni = read_table(folder / "ni_force_si.csv", ("t_s", "force_N"), min_rows=200)
    mr = read_table(folder / "mr_servo_si.csv", ("t_s", "v_m_per_s"), min_rows=200)
    t = mr["t_s"]
    force = np.interp(t, ni["t_s"] + RACK_SHIFT_S, ni["force_N"])
    dt = float(np.mean(np.diff(t)))
    b, a = signal.butter(2, 30.0 * 2.0 * dt)
    v = signal.filtfilt(b, a, mr["v_m_per_s"])
    force = signal.filtfilt(b, a, force)
    return t, v, np.gradient(v, dt), force


def _friction_fit(v, acc, force, v_min: float, mass: float | None = None) -> dict:
    """OLS of ``F = m*a + Fc + Fv*v`` over ``v > v_min`` [m/s], m free or ``mass`` [kg]."""
    m = v > v_min
    cols = [np.ones(m.sum()), v[m]] + ([acc[m]] if mass is None else [])
    y = force[m] - (0.0 if mass is None else mass * acc[m])
    th, cov, ms_e = lstsq(np.column_stack(cols), y)
    sd = np.sqrt(np.diag(cov))
    keys = ["Fc_N", "Fv_Nspm"] + (["m_kg"] if mass is None else [])
    out = {k: float(x) for k, x in zip(keys, th, strict=True)}
    out |= {k + "_std": float(s) for k, s in zip(keys, sd, strict=True)}
    out |= {"rms_residual_N": math.sqrt(ms_e), "n_samples": int(m.sum())}
    return out


def diagnose_rack_pinion(folder, v_min_m_per_s: float = 0.05) -> dict:
    """Friction of the single stroke: load-cell force aligned to the servo speed (author's +4 ms
    shift, 2nd-order 30 Hz zero-phase low-pass), acceleration by differences, OLS of
    ``F = m*a + Fc + Fv*v`` over ``v > v_min_m_per_s`` with m free and with m = 24.7 kg."""
    t, v, acc, force = _stroke(Path(folder))
    free = _friction_fit(v, acc, force, v_min_m_per_s)
    spread = [_friction_fit(v, acc, force, x) for x in (0.02, 0.1)]
    remainder = rack_remainder(t, v, acc, force, free, v_min_m_per_s)
    moving = np.flatnonzero(v > 0.01)
    after = t > t[moving[-1]] + 0.05
    return {
        "dataset": "rack-and-pinion stroke (KonradMnich/friction-identification)",
        "mass_free": free,
        "mass_fixed": {**_friction_fit(v, acc, force, v_min_m_per_s, RACK_MASS_KG), "m_kg": RACK_MASS_KG},
        "threshold_spread": {
            "v_min_m_per_s": [0.02, 0.1],
            "Fc_N": [s["Fc_N"] for s in spread],
            "Fv_Nspm": [s["Fv_Nspm"] for s in spread],
            "m_kg": [s["m_kg"] for s in spread],
        },
        "remainder": remainder,
        "speed_max_m_per_s": float(v.max()),
        "acceleration_range_m_per_s2": [float(acc.min()), float(acc.max())],
        "move_s": [float(t[moving[0]]), float(t[moving[-1]])],
        "force_at_rest_after_N": float(force[after].mean()) if np.any(after) else None,
        "reference_figures": dict(RACK_REFERENCE_FIGURES),
        "note": "the standard deviations assume white residuals; the load-cell force oscillates by "
        "10..20 N, so they are optimistic: the threshold spread is the more honest uncertainty",
        "cannot_say": [dict(c) for c in RACK_CANNOT_SAY],
    }
