"""The candidates read on the i channel: the measured current against the command
(amplifier lag, command delay)."""

from __future__ import annotations

import math

import numpy as np

from stribeck.core.diagnosis.candidates.base import Fitted, lowpass, u_hat_on
from stribeck.core.params import NOMINAL_RIG


def _shift(u: np.ndarray, T_s: float, dt: float) -> np.ndarray:
    """u delayed by T_s [s] >= 0 (linear interpolation between samples)."""
    k = T_s / dt
    n0 = math.floor(k)
    frac = k - n0
    a = np.concatenate([np.full(n0, u[0]), u[: len(u) - n0]]) if n0 else u
    b = np.concatenate([np.full(n0 + 1, u[0]), u[: len(u) - n0 - 1]])
    return (1 - frac) * a + frac * b


def _transfer(u: np.ndarray, y: np.ndarray, mask: np.ndarray, fs: float, nper: int = 256):
    """Welch estimate of Y/U over the segments of ``mask``: (f [Hz], H, coherence)."""
    from scipy import signal

    idx = np.flatnonzero(mask)
    runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
    Puy = Puu = Pyy = 0.0
    for r in runs:
        if len(r) < nper:
            continue
        f, a = signal.csd(u[r], y[r], fs=fs, nperseg=nper)
        _, b = signal.welch(u[r], fs=fs, nperseg=nper)
        _, c = signal.welch(y[r], fs=fs, nperseg=nper)
        Puy, Puu, Pyy = Puy + a, Puu + b, Pyy + c
    H = Puy / np.maximum(Puu, 1e-300)
    coh = np.abs(Puy) ** 2 / np.maximum(Puu * Pyy, 1e-300)
    return f, H, coh


def _i_candidate(name, rec, nom, grid, model, param_of, i_of_u, device="cpu"):
    """Fit a transfer ``model(f, g)`` from command to measured current in the frequency
    domain (fit segments), score it on the held-out segments' transfer (coherence-weighted
    squared error; "before" is the ideal amplifier, H = 1)."""
    if rec.i is None:
        return None
    fs = rec.rate_hz
    f, Hf, cf = _transfer(rec.u, rec.i, rec.fit, fs)
    _, Hh, ch = _transfer(rec.u, rec.i, ~rec.fit, fs)
    band = (f > 2.0) & (f < 0.45 * fs)
    wf, wh = cf[band], ch[band]
    errs = [np.sum(wf * np.abs(Hf[band] - model(f[band], g)) ** 2) for g in grid]
    k = int(np.argmin(errs))
    g = float(grid[k])
    before = float(np.sum(wh * np.abs(Hh[band] - 1.0) ** 2) / np.sum(wh))
    after = float(np.sum(wh * np.abs(Hh[band] - model(f[band], g)) ** 2) / np.sum(wh))
    # nested test: a lag and a delay both shift the phase; the joint model says which one the
    # data need (a lag is a loss of gain too, a delay is not)
    tau_j, T_j = _joint_amplifier(f[band], Hf[band], wf)
    # a phase lag without a loss of gain at 1 kHz is a delay
    needed = {"current_lag": tau_j >= LAG_MIN_S, "time_delay": tau_j < LAG_MIN_S or T_j >= JOINT_DELAY_MIN_S}[name]
    if not needed:
        after = before
    i_g = i_of_u(g)
    joint = _shift(lowpass(rec.u, 1 - math.exp(-rec.dt_s / tau_j)) if tau_j > 0 else rec.u, T_j, rec.dt_s)
    extra = {"T_s": g, "correction": rec.u - i_g, "joint_tau_s": tau_j, "joint_delay_s": T_j,
             "joint_correction": rec.u - joint}  # fmt: skip
    return Fitted(name, "i", param_of(g), 1, before, after, u_hat_on(rec, nom, i_g, device), extra)


JOINT_DELAY_MIN_S = 5e-5
"""half a loop step: a joint fit's delay below this is no delay"""


def _joint_amplifier(f: np.ndarray, H: np.ndarray, w: np.ndarray) -> tuple[float, float]:
    """(tau [s], T [s]) of the best H = exp(-j w T) / (1 + j w tau) on a grid (tau 0 or from
    0.1 ms, T from 0)."""
    taus = np.concatenate([[0.0], np.geomspace(1e-4, 1e-2, 40)])
    Ts = np.linspace(0.0, 1.5e-3, 61)
    jw = 2j * np.pi * f
    lag = 1.0 / (1.0 + jw[None, :] * taus[:, None])  # (A, F)
    dl = np.exp(-jw[None, :] * Ts[:, None])  # (B, F)
    model = lag[:, None, :] * dl[None, :, :]
    err = np.sum(w * np.abs(H[None, None, :] - model) ** 2, axis=2)
    a, b = np.unravel_index(int(np.argmin(err)), err.shape)
    return float(taus[a]), float(Ts[b])


LAG_MIN_S = 5e-4
"""A first-order lag shorter than this is, at 1 kHz, a phase shift without a measurable loss of
gain, i.e. a delay: lags are scanned from here, delays up to 1.5 ms."""


def _lag_params(tau_s: float) -> dict:
    return {"tau_ms": tau_s * 1e3}


def _delay_params(T_s: float) -> dict:
    return {"samples": round(T_s / NOMINAL_RIG.dt_s), "delay_ms": T_s * 1e3}


def joint_params(f: Fitted) -> dict[str, dict]:
    """The parameters of a lag and a delay found together: the joint model's, as each alone
    takes some of the other's phase."""
    return {"current_lag": _lag_params(f.extra["joint_tau_s"]), "time_delay": _delay_params(f.extra["joint_delay_s"])}


def cand_current_lag(rec, nom, device="cpu"):
    taus = np.geomspace(LAG_MIN_S, 1e-2, 50)
    return _i_candidate(
        "current_lag",
        rec,
        nom,
        taus,
        lambda f, tau: 1.0 / (1.0 + 2j * np.pi * f * tau),
        _lag_params,
        lambda T: lowpass(rec.u, 1 - math.exp(-rec.dt_s / T)),
        device,
    )


def cand_time_delay(rec, nom, device="cpu"):
    Ts = np.linspace(1e-5, 1.5e-3, 150)
    return _i_candidate(
        "time_delay",
        rec,
        nom,
        Ts,
        lambda f, T: np.exp(-2j * np.pi * f * T),
        _delay_params,
        lambda T: _shift(rec.u, T, rec.dt_s),
        device,
    )
