"""The candidate read on the theta channel: the measured velocity against the motor angle's
derivative (the velocity the controller saw: encoder filtering and lag)."""

from __future__ import annotations

import math

import numpy as np

from stribeck.core.diagnosis import data
from stribeck.core.diagnosis.candidates.base import Channel, Fitted, batched_lstsq, heldout_ms, lowpass, smooth
from stribeck.core.diagnosis.nominal import J_PRIME, friction_columns


def _dtheta(rec) -> np.ndarray:
    return np.gradient(rec.theta, rec.t)


def cand_velocity_sensing(rec, nom, device="cpu"):
    if rec.theta is None:
        return None
    wt = _dtheta(rec)
    taus = np.concatenate([[0.0], np.geomspace(1e-4, 5e-3, 30)])
    preds = np.stack([wt if tau == 0 else lowpass(wt, 1 - math.exp(-rec.dt_s / tau)) for tau in taus])
    fit_ms = np.mean((preds[:, rec.fit] - rec.omega[rec.fit]) ** 2, axis=1)
    k = int(np.argmin(fit_ms))
    held = ~rec.fit
    before = heldout_ms(rec.omega - wt, held)
    after = heldout_ms(rec.omega - preds[k], held)
    # the u model: the inverse dynamics on the angle's motion instead of the reported velocity
    tau = float(taus[k])
    w_true = smooth(wt, 5)
    dw_true = np.gradient(w_true, rec.t)
    ch = Channel("u", rec.u - J_PRIME * dw_true, data.moving_mask(w_true, rec.rate_hz, guard=0))
    X = friction_columns(w_true, nom.omega_s_rps)[None]
    _, pred = batched_lstsq(X, ch.y, rec.fit & ch.sel, device)
    u_hat = J_PRIME * dw_true + pred[0]
    return Fitted(
        "velocity_sensing",
        "theta",
        {"filter_ms": max(0.0, tau * 1e3 - 0.5), "lag_ms": tau * 1e3},
        1,
        before,
        after,
        u_hat,
        {"omega_from_theta": w_true},
    )
