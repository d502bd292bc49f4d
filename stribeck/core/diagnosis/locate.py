"""Step 3: where the gap lies. The squared current residual's share by velocity band, near
reversals, direction, position along the stroke, motor-angle phase and harmonic, frequency
band and time; and which effects a recording cannot reveal at all."""

from __future__ import annotations

import itertools

import numpy as np

from stribeck.core.diagnosis.data import SLOW_RPS, STANDSTILL_RPS, Recording

VELOCITY_BANDS_RPS = (SLOW_RPS, STANDSTILL_RPS, 0.5, 2.0, 5.0, 10.0, np.inf)
FREQUENCY_BANDS_HZ = (0.0, 1.0, 5.0, 20.0, 50.0, np.inf)
REVERSAL_S = 0.03
"""samples this close to a sign change of omega are 'near reversals' [s]"""


def _shares(r2: np.ndarray, labels: list[str], groups: np.ndarray, kind: str) -> list[dict]:
    total = r2.sum()
    out = []
    for j, lab in enumerate(labels):
        m = groups == j
        if m.any():
            out.append({"kind": kind, "where": lab, "share": float(r2[m].sum() / total), "fraction": float(m.mean())})
    return out


def locations(rec: Recording, r: np.ndarray, top: int = 5) -> dict:
    """Shares of sum(r^2) over the moving samples, by kind; ``top``: the locations whose share
    most exceeds their share of the samples (a share is a fraction of the gap, 0-1)."""
    m = rec.moving
    w, rr = rec.omega[m], r[m]
    r2 = rr * rr
    if r2.sum() <= 0:
        return {"all": [], "top": []}
    out = []
    vb = np.digitize(np.abs(w), VELOCITY_BANDS_RPS) - 1
    labels = [f"|omega| {a:g}-{b:g} rps" for a, b in itertools.pairwise(VELOCITY_BANDS_RPS)]
    out += _shares(r2, labels, vb, "velocity")
    flips = np.flatnonzero(np.diff(np.sign(rec.omega)) != 0)
    near = np.zeros(rec.n, dtype=bool)
    span = max(1, round(REVERSAL_S * rec.rate_hz))
    for k in flips:
        near[max(0, k - span) : k + span + 1] = True
    out += _shares(r2, ["away from reversals", "near reversals"], near[m].astype(int), "reversal")
    out += _shares(r2, ["moving -", "moving +"], (w > 0).astype(int), "direction")
    x = rec.position_m
    if x is not None:
        xm = x[m]
        edges = np.arange(np.floor(xm.min() * 100) / 100, xm.max() + 0.01, 0.01)
        if len(edges) >= 2:
            g = np.clip(np.digitize(xm, edges) - 1, 0, len(edges) - 2)
            out += _shares(
                r2,
                [f"x {a * 100:.0f}-{b * 100:.0f} cm" for a, b in itertools.pairwise(edges)],
                g,
                "position",
            )
    if rec.theta is not None:
        ph = np.mod(rec.theta[m], 1.0)
        g = np.minimum((ph * 8).astype(int), 7)
        out += _shares(r2, [f"motor angle {j}/8-{j + 1}/8 rev" for j in range(8)], g, "motor_angle")
        # the single motor-angle harmonic that explains most of the residual
        th = rec.theta[m]
        best, best_n = 0.0, 0
        for n in range(1, 41):
            X = np.column_stack([np.sin(2 * np.pi * n * th), np.cos(2 * np.pi * n * th)])
            c, *_ = np.linalg.lstsq(X, rr, rcond=None)
            e = 1.0 - np.sum((rr - X @ c) ** 2) / r2.sum()
            if e > best:
                best, best_n = e, n
        out.append(
            {
                "kind": "motor_angle_harmonic",
                "where": f"{best_n} per motor rev",
                "share": float(best),
                "fraction": 2.0 / len(rr),
            }
        )
    full = np.where(m, r, 0.0)
    P = np.abs(np.fft.rfft(full)) ** 2
    f = np.fft.rfftfreq(rec.n, rec.dt_s)
    fb = np.digitize(f, FREQUENCY_BANDS_HZ) - 1
    labels = [f"{a:g}-{b:g} Hz" if np.isfinite(b) else f"> {a:g} Hz" for a, b in itertools.pairwise(FREQUENCY_BANDS_HZ)]
    for j, lab in enumerate(labels):
        sel = fb == j
        if sel.any():
            out.append(
                {
                    "kind": "frequency",
                    "where": lab,
                    "share": float(P[sel].sum() / P.sum()),
                    "fraction": float(sel.mean()),
                }
            )
    tb = np.minimum(((rec.t[m] - rec.t[0]) / (rec.t[-1] - rec.t[0] + 1e-12) * 10).astype(int), 9)
    T = rec.t[-1] - rec.t[0]
    out += _shares(r2, [f"t {j * T / 10:.0f}-{(j + 1) * T / 10:.0f} s" for j in range(10)], tb, "time")
    ranked = sorted(out, key=lambda e: e["share"] - e["fraction"], reverse=True)
    return {"all": out, "top": [{"where": e["where"], "kind": e["kind"], "share": e["share"]} for e in ranked[:top]]}


def _missing_channels(rec: Recording) -> list[tuple[str, str]]:
    """The effects whose channel the recording lacks: (name, why)."""
    out = []
    if rec.i is None:
        out += [("current_lag", "no measured current (column i)"),
                ("time_delay", "no measured current (column i): a delay would look like a lag")]  # fmt: skip
    if rec.theta is None or rec.x is None:
        why = "needs both the motor angle theta and the carriage position x"
        out += [("string_compliance", why), ("backlash", why)]
    if rec.theta is None:
        out += [("cogging", "no motor angle (column theta)"),
                ("velocity_sensing", "no motor angle (column theta) to check the velocity against")]  # fmt: skip
    elif np.ptp(rec.theta) < 2.0:
        out.append(("cogging", f"the motor turned {np.ptp(rec.theta):.2f} rev: too little for a ripple per rev"))
    return out


def _too_little(rec: Recording) -> list[tuple[str, str]]:
    """The effects the recording's motion does not excite: (name, why)."""
    out = []
    x = rec.position_m
    if x is None or np.ptp(x) < 0.02:
        out.append(("position_friction", "the carriage did not travel 2 cm"))
    if rec.t[-1] - rec.t[0] < 20.0:
        out.append(("thermal_drift", "shorter than 20 s"))
    if np.mean(np.abs(rec.omega) > 1.0) < 0.1:
        out.append(("thermal_drift", "too little time above 1 rps for the viscous term"))
    if np.std(rec.domega) < 5.0:
        out.append(("payload", "too little acceleration to see inertia"))
    flips = int(np.sum(np.diff(np.sign(rec.omega[rec.moving])) != 0))
    if flips < 4:
        out.append(("dynamic_friction", f"{flips} velocity reversals: bristle effects show at reversals"))
    if min(np.mean(rec.omega > 0.02), np.mean(rec.omega < -0.02)) < 0.05:
        out.append(("direction_asymmetry", "the drive moved (almost) only one way"))
    return out


def not_excited(rec: Recording) -> list[dict]:
    """Effects this recording cannot reveal, with the reason."""
    return [{"name": name, "why": why} for name, why in (*_missing_channels(rec), *_too_little(rec))]
