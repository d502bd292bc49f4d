"""The HSM150 data set diagnosed: open-loop torque steps of a servo motor (malik-robert/
HSM150-data). Steady states before and after each step give the Coulomb + viscous torque per
direction, the step's time constant the inertia, and the remainder what neither carries. The
data's layout is described in ``shared/data/real/hsm150/README.md``."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from scipy import optimize, signal

from stribeck.core.diagnosis.nominal import lstsq
from stribeck.core.diagnosis.realdata.table import named_remainder, read_table
from stribeck.core.diagnosis.remainder import lagged
from stribeck.core.errors import DataError


def _line_fit(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """OLS of y = a + b*x: (a, b), their standard deviations, rms residual."""
    th, cov, ms_e = lstsq(np.column_stack([np.ones_like(x), x]), y)
    return th, np.sqrt(np.diag(cov)), math.sqrt(ms_e)


def _step_time_constant(t_s: np.ndarray, w: np.ndarray) -> tuple[float, float, float]:
    """First-order step fit w = w1 + (w2-w1)(1-exp(-t/T)): (w1, w2 [rad/s], T [s])."""
    res = optimize.least_squares(
        lambda p: p[0] + (p[1] - p[0]) * (1.0 - np.exp(-t_s / p[2])) - w,
        [w[:50].mean(), w[-500:].mean(), 1.0],
        bounds=([-np.inf, -np.inf, 1e-3], [np.inf, np.inf, 100.0]),
    )
    return float(res.x[0]), float(res.x[1]), float(res.x[2])


HSM_REMAINDER_HZ = 150.0
"""the residual and the library are low-passed here (zero-phase) [Hz], as the rig's metric"""
HSM_SLOW_HZ = 10.0
"""the speed the inertia term reads is low-passed here [Hz]: the encoder's quantum differentiated
twice is about 0.016 N m of noise at 150 Hz, the size of the residual itself (a step's time
constant is over a second)"""
HSM_ORDERS = tuple(range(1, 9))
"""motor-angle harmonics in the remainder's library [per rev]"""


def hsm150_remainder(raw: list[tuple[str, dict]], friction: dict, J_kgm2: float) -> dict:
    """What the per-direction Coulomb + viscous torque and the inertia leave in the measured
    torque of every run from the first steady state on: fitted on the repeats 1 and 2 of each
    command, scored on repeat 3 (whole runs held out), against a library of motor-angle
    harmonics (cogging, ripple), speed powers, time within the run and lagged acceleration.
    Also the slow part (below 5 Hz): the mean residual of each run's last steady state."""
    b, a = signal.butter(4, HSM_REMAINDER_HZ * 2.0 / 1000.0)
    bs, as_ = signal.butter(2, HSM_SLOW_HZ * 2.0 / 1000.0)
    ys, cols, held, offsets = [], [], [], {}
    for name, c in raw:
        t, pos, meas = c["t_s"], c["pos_rad"], c["torque_meas_Nm"]
        w = signal.filtfilt(bs, as_, np.gradient(pos, t))
        dw = np.gradient(w, t)
        sg = float(np.sign(w[-1]))
        fr = friction["positive" if sg > 0 else "negative"]
        r = signal.filtfilt(b, a, meas) - (J_kgm2 * dw + sg * (fr["Tc_Nm"] + fr["B_Nms_per_rad"] * np.abs(w)))
        first_level = np.abs(w[(t > t[-1] / 2 - 3.0) & (t < t[-1] / 2)]).mean()
        use = np.arange(t.size) >= int(np.argmax(np.abs(w) >= 0.9 * first_level))  # from the first steady state on
        offsets[name] = float(r[t > t[-1] - 3.0].mean())
        s = np.sign(w)
        lib = []
        for k in HSM_ORDERS:
            lib += [(f"cos({k} x angle)", "angle", f"N m, {k} per motor rev", np.cos(k * pos)),
                    (f"sin({k} x angle)", "angle", f"N m, {k} per motor rev", np.sin(k * pos))]  # fmt: skip
        lib += [
            ("w*|w|", "speed", "N m per (rad/s)^2 (a drag growing with the square of the speed)", w * np.abs(w)),
            ("w^3", "speed", "N m per (rad/s)^3", w**3),
            ("sign(w)*sqrt|w|", "speed", "N m per sqrt(rad/s), against the motion", s * np.sqrt(np.abs(w))),
            ("t", "time", "N m per s of the run, both directions", t - t[0]),
            ("t*sign(w)", "time", "N m per s of the run, against the motion", (t - t[0]) * s),
            ("dw/dt", "acceleration", "kg m^2 (inertia beyond the estimate)", dw),
            ("dw/dt(t-2 ms)", "acceleration", "kg m^2, 2 ms late", lagged(dw, 2)),
            ("dw/dt(t-5 ms)", "acceleration", "kg m^2, 5 ms late", lagged(dw, 5)),
        ]
        cols.append(np.column_stack([signal.filtfilt(b, a, col) for *_, col in lib])[use])
        ys.append(r[use])
        held.append(np.full(int(use.sum()), name.endswith("_3")))
    lib_all = [(n, v, u, col) for (n, v, u, _), col in zip(lib, np.vstack(cols).T, strict=True)]  # the same names
    h = np.concatenate(held)
    out = named_remainder(lib_all, np.concatenate(ys), ~h, h, "N m")
    vals = np.array(list(offsets.values()))
    out["run_offsets_Nm"] = offsets
    out["run_offset_std_Nm"] = float(vals.std(ddof=1)) if vals.size > 1 else None
    if out["run_offset_std_Nm"] is not None:
        out["finds"] += (
            f"; the last steady state's mean residual differs from run to run by {1e3 * out['run_offset_std_Nm']:.2g}"
            " mN m (std over the runs), which no term of the library can carry to a held-out repeat"
        )
    out["choice"] = (
        f"OMP (scikit-learn) on repeats 1 and 2, the number of terms on repeat 3; residual and terms low-passed "
        f"at {HSM_REMAINDER_HZ:g} Hz; the inertia term's speed at {HSM_SLOW_HZ:g} Hz"
    )
    return out


HSM_COLUMNS = ("t_s", "vel_rad_per_s", "torque_cmd_Nm", "torque_meas_Nm")


HSM_REFERENCE_FIGURES = {
    "J_catalog_kgm2": 1.2e-4,
    "B_catalog_Nms_per_rad": 7.03e-5,
    "J0_identified_kgm2": 1.2153e-4,
    "B0_identified_Nms_per_rad": 6.9498e-5,
    "source": "scalars in the MAT files / Parameters_HSM150.m (B0 is an incremental slope, no Coulomb)",
}
"""the data set's own figures, for comparison"""
HSM_CANNOT_SAY = (
    {
        "what": "friction below about 140 rad/s: Stribeck curve, stiction, breakaway",
        "why": "all steady states lie at 139..305 rad/s; Tc is an extrapolated intercept, and the "
        "start from rest is a torque step, not a ramp, so no breakaway level is seen",
    },
    {
        "what": "reversals, presliding and dynamic friction",
        "why": "no run crosses zero speed after the start",
    },
    {
        "what": "position-dependent friction or cogging",
        "why": "rotary motor spinning at 22..49 rev/s with the torque read from a current whose "
        "per-sample noise (about 0.02 N·m) is half the friction torque",
    },
    {
        "what": "thermal drift or the cause of the run-to-run scatter",
        "why": "20 s runs, no temperature or time-of-run record",
    },
    {
        "what": "which torque is the true one",
        "why": "measured torque is current times the catalog constant 0.0458 N·m/A; it differs "
        "from the command by up to about 26 % (at -0.03 N·m) and nothing independent measures torque",
    },
    {
        "what": "payload or load-side effects",
        "why": "one free-running motor, no load change; whether motor 2 is coupled is not documented",
    },
)
"""what these runs cannot tell, and why"""


def _run_summary(name: str, c: dict, window_s: float) -> dict:
    """One run's steady states (the last ``window_s`` [s] before the step and before the end)
    and its step's time constant."""
    t, w, cmd, meas = (c[k] for k in HSM_COLUMNS)
    k = int(np.flatnonzero(np.diff(cmd) != 0)[0]) + 1
    t_step = float(t[k])
    pre = (t >= t_step - window_s) & (t < t_step)
    post = t >= t[-1] - window_s
    w1, w2 = float(w[pre].mean()), float(w[post].mean())
    m1, m2 = float(meas[pre].mean()), float(meas[post].mean())
    _, _, T = _step_time_constant(t[k:] - t_step, w[k:])
    return {
        "run": name,
        "t_step_s": t_step,
        "torque_cmd_Nm": [float(cmd[pre].mean()), float(cmd[post].mean())],
        "torque_meas_Nm": [m1, m2],
        "speed_rad_per_s": [w1, w2],
        "speed_std_rad_per_s": [float(w[pre].std()), float(w[post].std())],
        "time_constant_s": T,
        "J_kgm2": (m2 - m1) * T / (w2 - w1),
        "J_from_cmd_kgm2": float(cmd[post].mean() - cmd[pre].mean()) * T / (w2 - w1),
    }


def _friction(runs: list[dict]) -> dict:
    """Coulomb + viscous torque per direction, a line through the steady states' |torque|."""
    friction = {}
    for name, sgn in (("positive", 1.0), ("negative", -1.0)):
        rs = [r for r in runs if np.sign(r["speed_rad_per_s"][1]) == sgn]
        if not rs:
            continue
        wv = np.array([x for r in rs for x in r["speed_rad_per_s"]])
        tm = np.array([x for r in rs for x in r["torque_meas_Nm"]])
        th, sd, rms = _line_fit(np.abs(wv), np.abs(tm))
        friction[name] = {
            "Tc_Nm": float(th[0]),
            "Tc_Nm_std": float(sd[0]),
            "B_Nms_per_rad": float(th[1]),
            "B_Nms_per_rad_std": float(sd[1]),
            "rms_residual_Nm": rms,
            "n_points": int(wv.size),
            "speed_range_rad_per_s": [float(np.abs(wv).min()), float(np.abs(wv).max())],
        }
    return friction


def _scatter(runs: list[dict]) -> list[dict]:
    """The steady states grouped by commanded torque: their speeds' scatter, measured over commanded."""
    levels: dict = {}
    for r in runs:
        for i in (0, 1):
            lv = levels.setdefault(round(r["torque_cmd_Nm"][i], 4), {"speed": [], "meas": []})
            lv["speed"].append(r["speed_rad_per_s"][i])
            lv["meas"].append(r["torque_meas_Nm"][i])
    return [
        {
            "torque_cmd_Nm": cmd,
            "n_states": len(v["speed"]),
            "speed_mean_rad_per_s": float(np.mean(v["speed"])),
            "speed_std_rad_per_s": float(np.std(v["speed"], ddof=1)) if len(v["speed"]) > 1 else None,
            "speed_range_rad_per_s": [float(min(v["speed"])), float(max(v["speed"]))],
            "torque_meas_mean_Nm": float(np.mean(v["meas"])),
            "meas_over_cmd": float(np.mean(v["meas"]) / cmd),
        }
        for cmd, v in sorted(levels.items())
    ]


def _inertia(runs: list[dict]) -> dict:
    J = np.array([r["J_kgm2"] for r in runs])
    Jc = np.array([r["J_from_cmd_kgm2"] for r in runs])
    return {
        "J_kgm2_mean": float(J.mean()),
        "J_kgm2_std": float(J.std(ddof=1)),
        "J_kgm2_range": [float(J.min()), float(J.max())],
        "J_from_cmd_kgm2_mean": float(Jc.mean()),
        "J_from_cmd_kgm2_std": float(Jc.std(ddof=1)),
        "basis": "J = dT_meas*T/dw with T the first-order time constant after the step; the same "
        "with the commanded torque step in J_from_cmd",
    }


def diagnose_hsm150(folder, window_s: float = 3.0) -> dict:
    """Steady states (last ``window_s`` [s] before the step and before the end) of every
    ``idf_*.csv.gz`` run: Coulomb + viscous torque per direction from the measured (current)
    torque, inertia from the step time constant, run-to-run scatter, command vs measurement."""
    files = sorted(Path(folder).glob("idf_*.csv.gz"))
    if not files:
        raise DataError(f"{folder}: no idf_*.csv.gz runs")
    raw = [(f.name.removesuffix(".csv.gz"), read_table(f, (*HSM_COLUMNS, "pos_rad"))) for f in files]
    runs = [_run_summary(name, c, window_s) for name, c in raw]
    friction = _friction(runs)
    inertia = _inertia(runs)
    return {
        "dataset": "HSM150 torque steps (malik-robert/HSM150-data)",
        "runs": runs,
        "friction_from_measured_torque": friction,
        "inertia": inertia,
        "scatter_by_command": _scatter(runs),
        "remainder": hsm150_remainder(raw, friction, inertia["J_kgm2_mean"]) if len(friction) == 2 else None,
        "reference_figures": dict(HSM_REFERENCE_FIGURES),
        "cannot_say": [dict(c) for c in HSM_CANNOT_SAY],
    }
