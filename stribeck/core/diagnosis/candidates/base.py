"""Step 4: the candidate effects, each fitted on the fitting part of a recording and scored on
the part the fit never saw.

Every candidate reads the channel where its physics shows first (its ``channel``):

* ``u``: the current residual u - u_hat of the inverse dynamics (friction shapes, cogging,
  inertia, drift, bristles);
* ``i``: the measured current against the command (amplifier lag, command delay);
* ``x``: the carriage against the motor, delta = theta - x/travel (string, backlash);
* ``theta``: the measured velocity against the angle's derivative (encoder velocity).

and also gives a corrected prediction of u, so that every candidate is scored on the same
gap metric (``heldout_shrink``). Nonlinear parameters (harmonic number, wavelength, time
constants, bristle stiffness) are scanned on a grid and the linear ones solved for the whole
grid at once by batched least squares in torch (CPU here; ``device`` takes a GPU).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch
from numba import njit

from stribeck.core.diagnosis import data
from stribeck.core.diagnosis.data import TRAVEL_M_PER_REV, Recording, ms
from stribeck.core.diagnosis.nominal import J_PRIME, NominalFit, friction_columns
from stribeck.core.params import NOMINAL_RIG

J_MOTOR = NOMINAL_RIG.J_rotor_kgm2 * 2 * math.pi / NOMINAL_RIG.k_t_Nm_per_A
J_CARRIAGE = NOMINAL_RIG.J_carriage_kgm2 * 2 * math.pi / NOMINAL_RIG.k_t_Nm_per_A


@dataclass
class Channel:
    """One channel's data: target ``y`` and the samples where it is scored."""

    name: str
    y: np.ndarray
    sel: np.ndarray


@dataclass
class Fitted:
    """A candidate fitted on the fitting part."""

    name: str
    channel: str
    params: dict
    n_params: int
    channel_before: float
    """held-out MS of the channel without the effect [unit^2]"""
    channel_after: float
    u_hat: np.ndarray
    """the corrected prediction of u [A]"""
    extra: dict = field(default_factory=dict)


def batched_lstsq(X: np.ndarray, y: np.ndarray, fit: np.ndarray, device: str = "cpu") -> tuple[np.ndarray, np.ndarray]:
    """Least squares for a batch of designs X (B x N x p) against y (N), fitted on the rows
    ``fit``: returns (coefficients B x p, predictions B x N)."""
    Xt = torch.as_tensor(X, dtype=torch.float64, device=device)
    yt = torch.as_tensor(y, dtype=torch.float64, device=device)
    f = torch.as_tensor(fit, device=device)
    Xf = Xt[:, f, :]
    # column scaling keeps the normal equations well conditioned
    scale = Xf.abs().amax(dim=1, keepdim=True).clamp_min(1e-30)
    A = Xf / scale
    sol = torch.linalg.lstsq(A, yt[f].expand(Xt.shape[0], -1).unsqueeze(-1), driver="gelsd").solution
    coef = sol.squeeze(-1) / scale.squeeze(1)
    pred = torch.einsum("bnp,bp->bn", Xt, coef)
    return coef.cpu().numpy(), pred.cpu().numpy()


def _heldout_ms(r: np.ndarray, sel: np.ndarray) -> float:
    return ms(r[sel])


def _u_ms(rec: Recording, r: np.ndarray, sel: np.ndarray) -> float:
    """Held-out MS of a current residual as the gap metric takes it (low-passed) [A^2]."""
    return ms(data.metric_residual(rec, r)[sel])


def _scan(X: np.ndarray, ch: Channel, rec: Recording, device: str) -> tuple[int, np.ndarray, np.ndarray]:
    """Best grid point by MS on the fitting part: (index, coefficients, prediction)."""
    coef, pred = batched_lstsq(X, ch.y, rec.fit & ch.sel, device)
    fit_ms = np.mean((pred[:, rec.fit & ch.sel] - ch.y[rec.fit & ch.sel]) ** 2, axis=1)
    k = int(np.argmin(fit_ms))
    return k, coef[k], pred[k]


def _scan_extra(
    B0: np.ndarray, E: np.ndarray, ch: Channel, rec: Recording, device: str
) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """``_scan`` over the designs [B0, E[b]] (B0: N x p0 columns shared by all, E: B x N x q),
    solved without building them: the extra columns' coefficients from what the base columns
    leave of y and of each E[b] on the fitting rows (Frisch-Waugh-Lovell), the base's from the
    rest; the same least-squares fits as ``_scan`` on the joined designs, in a fraction of the
    memory traffic. Returns (index, coefficients [base, extra], prediction, base-only prediction)."""
    f = torch.as_tensor(rec.fit & ch.sel, device=device)
    A0 = torch.as_tensor(B0, dtype=torch.float64, device=device)
    y = torch.as_tensor(ch.y, dtype=torch.float64, device=device)[f]
    s0 = A0[f].abs().amax(dim=0).clamp_min(1e-30)
    U, S, Vh = torch.linalg.svd(A0[f] / s0, full_matrices=False)
    cut = (S[0] if len(S) else 0.0) * torch.finfo(torch.float64).eps * max(U.shape)  # gelsd's
    keep = S.gt(cut)
    U, S, Vh = U[:, keep], S[keep], Vh[keep]
    Ef = torch.as_tensor(E, dtype=torch.float64, device=device)[:, f, :]
    se = Ef.abs().amax(dim=1, keepdim=True).clamp_min(1e-30)
    Ef = Ef / se
    ry = y - U @ (U.T @ y)
    rE = Ef - torch.einsum("nr,brq->bnq", U, torch.einsum("nr,bnq->brq", U, Ef))
    G = rE.transpose(1, 2) @ rE
    b = torch.einsum("bnq,n->bq", rE, ry)
    ce = (torch.linalg.pinv(G, hermitian=True) @ b.unsqueeze(-1)).squeeze(-1)
    rss = ry @ ry - (b * ce).sum(dim=1)
    k = int(torch.argmin(rss))
    base_of = lambda r: (Vh.T @ ((U.T @ r) / S)) / s0  # noqa: E731  the base's coefficients for rows r
    c0 = base_of(y - Ef[k] @ ce[k])
    coef = torch.cat([c0, ce[k] / se[k, 0]])
    Ek = torch.as_tensor(E[k], dtype=torch.float64, device=device)
    pred = A0 @ c0 + Ek @ coef[len(c0) :]
    base_pred = A0 @ base_of(y)
    return k, coef.cpu().numpy(), pred.cpu().numpy(), base_pred.cpu().numpy()


# --- the u channel ------------------------------------------------------------------------------
def u_channel(rec: Recording) -> Channel:
    return Channel("u", rec.u - J_PRIME * rec.domega, rec.moving)


def base_design(rec: Recording, nom: NominalFit, omega=None) -> np.ndarray:
    """The nominal friction regressors, and those of an effect already found."""
    B = friction_columns(rec.omega if omega is None else omega, nom.omega_s_rps)
    return B if rec.known is None else np.column_stack([B, rec.known])


def _levels(omega: np.ndarray, nom: NominalFit) -> np.ndarray:
    """|Coulomb + Stribeck| part of the fitted curve at omega, signed [A]."""
    return np.sign(omega) * (nom.F_C_A + (nom.F_S_A - nom.F_C_A) * np.exp(-((omega / nom.omega_s_rps) ** 2)))


def _u_fitted(name, rec, nom, extra_cols, params_of, n_params, device, base=None, y=None) -> Fitted:
    """A u-channel candidate whose extra regressors form a grid (B x N x q)."""
    ch = u_channel(rec) if y is None else Channel("u", y, rec.moving)
    B0 = base_design(rec, nom) if base is None else base
    k, coef, pred, base_pred = _scan_extra(B0, extra_cols, ch, rec, device)
    held = ~rec.fit & ch.sel
    u_hat = rec.u - (ch.y - pred)
    q = extra_cols.shape[2]
    correction = extra_cols[k] @ coef[-q:] if name != "dynamic_friction" else None
    return Fitted(
        name,
        "u",
        params_of(k, coef),
        n_params,
        _u_ms(rec, ch.y - base_pred, held),
        _u_ms(rec, ch.y - pred, held),
        u_hat,
        {"grid_index": k, "correction": correction, "columns": extra_cols[k]},
    )


def cand_payload(rec, nom, device="cpu"):
    extra = rec.domega[None, :, None]

    def params(k, c):
        J = J_PRIME + c[-1]
        factor = 1.0 + (J - J_PRIME) / J_CARRIAGE
        return {"mass_factor": float(factor), "J_prime_A_per_rps2": float(J)}

    return _u_fitted("payload", rec, nom, extra, params, 1, device)


def cand_direction_asymmetry(rec, nom, device="cpu"):
    w = rec.omega
    pos = (w > 0).astype(float)
    s = np.exp(-((w / nom.omega_s_rps) ** 2))
    extra = np.column_stack([pos * s, pos * w])[None]  # Coulomb asymmetry is the offset's column

    def params(k, c):
        (st, co, fv, off), (d_st, d_fv) = c[:4], c[-2:]
        up = np.array([co + off + st + d_st, fv + d_fv])  # F_S+, F_v+
        down = np.array([co - off + st, fv])  # F_S-, F_v-
        fc_up, fc_down = co + off, co - off
        ratio = float(np.mean([fc_up / fc_down, up[0] / down[0], up[1] / down[1]]) - 1.0)
        return {
            "ratio": abs(ratio) if ratio >= 0 else abs(1.0 / (1.0 + ratio) - 1.0),
            "direction": 1 if ratio >= 0 else -1,
            "F_C_plus_A": float(fc_up),
            "F_C_minus_A": float(fc_down),
            "F_v_plus_A_per_rps": float(up[1]),
            "F_v_minus_A_per_rps": float(down[1]),
        }

    f = _u_fitted("direction_asymmetry", rec, nom, extra, params, 2, device)
    # On a horizontal drive with a torque-mode amplifier, the nominal fit's offset is a
    # difference between the directions' Coulomb levels: this channel's "before" is the
    # symmetric curve without it.
    ch = u_channel(rec)
    sym = base_design(rec, nom)
    sym = np.delete(sym, 3, axis=1)
    pred = batched_lstsq(sym[None], ch.y, rec.fit & ch.sel, device)[1][0]
    f.channel_before = _u_ms(rec, ch.y - pred, ~rec.fit & ch.sel)
    return f


def cand_position_friction(rec, nom, device="cpu"):
    """Friction along the stroke: the Coulomb + Stribeck level times a sine of the position
    (wavelength scanned) or a raised-cosine bump (centre and width scanned), the best grid
    point then refined between its neighbours (a bump 1.2 cm wide, 2 mm off the nearest of
    centres 5.4 mm apart, leaves 40 % of itself)."""
    if rec.x is None and rec.theta is None:
        return None
    x = rec.position_m
    lev = _levels(rec.omega, nom)

    def cols(p):
        if p[0] == "sine":
            a = 2 * np.pi * x / p[1]
            return np.column_stack([lev * np.sin(a), lev * np.cos(a)])
        d = x - p[1]
        b = np.where(np.abs(d) < p[2] / 2, 0.5 * (1 + np.cos(2 * np.pi * d / p[2])), 0.0)
        return np.column_stack([lev * b, np.zeros_like(b)])

    waves = np.geomspace(0.04, 0.25, 28)
    lo, hi = np.percentile(x, [1, 99])
    centers = np.linspace(lo, hi, 24)
    widths = np.array([0.01, 0.015, 0.02, 0.025, 0.035])
    grid = [("sine", lam) for lam in waves] + [("bump", c, wd) for c in centers for wd in widths]
    best = grid[_scan_extra(base_design(rec, nom), np.stack([cols(p) for p in grid]), u_channel(rec), rec, device)[0]]
    if best[0] == "sine":  # the neighbours' wavelengths, the best one in the middle
        step = waves[1] / waves[0]
        fine = [("sine", lam) for lam in best[1] * np.geomspace(1 / step, step, 9)]
    else:
        dc = centers[1] - centers[0]
        wds = best[2] * np.geomspace(0.8, 1.25, 5)
        fine = [("bump", c, wd) for c in best[1] + np.linspace(-dc, dc, 9) for wd in wds]

    def params(k, c):
        p = fine[k]
        if p[0] == "sine":
            a, b = c[-2], c[-1]
            amp, phase = float(math.hypot(a, b)), float(math.atan2(b, a) % (2 * math.pi))
            return {"shape": "sine", "amplitude": amp, "wavelength_m": float(p[1]), "phase_rad": phase}
        return {"shape": "bump", "amplitude": float(c[-2]), "center_m": float(p[1]), "width_m": float(p[2])}

    return _u_fitted("position_friction", rec, nom, np.stack([cols(p) for p in fine]), params, 4, device)


def cand_cogging(rec, nom, device="cpu"):
    """A ripple sin/cos(2 pi n theta) per motor rev. Its apparent amplitude and phase may change
    with the ripple's frequency n*omega (the 1 kHz inverse dynamics delays and attenuates a
    ripple that lasts a few samples), so the columns come again times p = n*omega*dt and p^2."""
    if rec.theta is None:
        return None
    ns = np.arange(1, 41)
    ph = 2 * np.pi * ns[:, None] * rec.theta[None, :]
    p = ns[:, None] * rec.omega[None, :] * rec.dt_s
    s, c = np.sin(ph), np.cos(ph)
    extra = np.stack([s, c, s * p, c * p, s * p * p, c * p * p], axis=2)

    def params(k, coef):
        a, b = coef[-6], coef[-5]  # u ~ a sin + b cos = A sin(2 pi n theta + phase), at low speed
        return {"amplitude_A": float(math.hypot(a, b)), "per_rev": int(ns[k]), "phase_rad": float(math.atan2(b, a))}

    return _u_fitted("cogging", rec, nom, extra, params, 7, device)


def cand_thermal_drift(rec, nom, device="cpu"):
    """Viscous friction relaxing from a cold start: F_v(t) = F_v0 - a*(1 - exp(-t/tau)), tau
    scanned from 20 s to 2000 s (a long tau is a linear drift)."""
    tt = rec.t - rec.t[0]
    taus = np.geomspace(20.0, 2000.0, 30)
    extra = np.stack([rec.omega * (np.exp(-tt / tau) - 1.0) for tau in taus])[:, :, None]

    def params(k, c):
        fv, a = c[2], c[-1]  # F_v(t) = fv + a*(exp(-t/tau) - 1)
        fall = float(a * (1.0 - math.exp(-60.0 / taus[k])) / fv) if fv > 0 else float("nan")
        return {"fall_per_min": fall, "F_v0_A_per_rps": float(fv), "tau_s": float(taus[k])}

    return _u_fitted("thermal_drift", rec, nom, extra, params, 2, device)


@njit(cache=True)
def _lugre_along(omega, dt, sigma0, f_s, f_c, w_s):
    """Bristle friction sigma0*z along a measured velocity (the static levels of the fit) [A]."""
    n = omega.shape[0]
    out = np.empty(n)
    z = 0.0
    for k in range(n):
        w = omega[k]
        g = f_c + (f_s - f_c) * math.exp(-((w / w_s) ** 2))
        a = sigma0 * abs(w) / g
        if a * dt < 1e-12:
            z = z + dt * w
        else:
            zs = g / sigma0 if w > 0 else -g / sigma0
            z = zs + (z - zs) * math.exp(-a * dt)
        out[k] = sigma0 * z
    return out


def cand_dynamic_friction(rec, nom, device="cpu"):
    sigmas = np.geomspace(5.0, 400.0, 20)
    fs, fc, ws = max(nom.F_S_A, 1e-4), max(nom.F_C_A, 1e-4), nom.omega_s_rps
    lug = np.stack([_lugre_along(rec.omega, rec.dt_s, s, fs, fc, ws) for s in sigmas])
    # the bristle force replaces the static Coulomb + Stribeck part: regress on it, viscous, offset
    extra = np.stack([np.column_stack([lg, rec.omega, np.ones_like(lg)]) for lg in lug])
    B0 = np.zeros((rec.n, 0)) if rec.known is None else rec.known

    def params(k, c):
        return {"sigma0_A_per_rev": float(sigmas[k]), "level_scale": float(c[-3])}

    f = _u_fitted("dynamic_friction", rec, nom, extra, params, 2, device, base=B0)
    # "before" is the static model, fitted the same way
    ch = u_channel(rec)
    base_pred = batched_lstsq(base_design(rec, nom)[None], ch.y, rec.fit & ch.sel, device)[1][0]
    f.channel_before = _u_ms(rec, ch.y - base_pred, ~rec.fit & ch.sel)
    return f


# --- the i channel: amplifier lag and command delay ------------------------------------------------
@njit(cache=True)
def _lowpass_nb(u, a):
    out = np.empty_like(u)
    y = u[0]
    for k in range(u.shape[0]):
        y = y + a * (u[k] - y)
        out[k] = y
    return out


def _lowpass(u: np.ndarray, a: float) -> np.ndarray:
    return _lowpass_nb(u, a)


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
    extra = {"T_s": g, "correction": rec.u - i_g, "joint_tau_s": tau_j, "joint_delay_s": T_j}
    return Fitted(name, "i", param_of(g), 1, before, after, _u_hat_amplifier(rec, nom, i_g, device), extra)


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


def _u_hat_amplifier(rec, nom, i_of_u: np.ndarray, device: str = "cpu") -> np.ndarray:
    """u_hat with an amplifier model A between command and current: the inverse dynamics
    (friction refitted) predicts the current, so u_hat = i_hat + (u - A(u)) and
    u - u_hat = A(u) - i_hat."""
    y = i_of_u - J_PRIME * rec.domega
    _, pred = batched_lstsq(base_design(rec, nom)[None], y, rec.fit & rec.moving, device)
    return rec.u - (y - pred[0])


LAG_MIN_S = 5e-4
"""A first-order lag shorter than this is, at 1 kHz, a phase shift without a measurable loss of
gain, i.e. a delay: lags are scanned from here, delays up to 1.5 ms."""


def cand_current_lag(rec, nom, device="cpu"):
    taus = np.geomspace(LAG_MIN_S, 1e-2, 50)
    return _i_candidate(
        "current_lag",
        rec,
        nom,
        taus,
        lambda f, tau: 1.0 / (1.0 + 2j * np.pi * f * tau),
        lambda T: {"tau_ms": T * 1e3},
        lambda T: _lowpass(rec.u, 1 - math.exp(-rec.dt_s / T)),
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
        lambda T: {"samples": round(T / NOMINAL_RIG.dt_s), "delay_ms": T * 1e3},
        lambda T: _shift(rec.u, T, rec.dt_s),
        device,
    )


# --- the theta channel: the velocity the controller saw -------------------------------------------
def _dtheta(rec) -> np.ndarray:
    return np.gradient(rec.theta, rec.t)


def cand_velocity_sensing(rec, nom, device="cpu"):
    if rec.theta is None:
        return None
    wt = _dtheta(rec)
    taus = np.concatenate([[0.0], np.geomspace(1e-4, 5e-3, 30)])
    preds = np.stack([wt if tau == 0 else _lowpass(wt, 1 - math.exp(-rec.dt_s / tau)) for tau in taus])
    fit_ms = np.mean((preds[:, rec.fit] - rec.omega[rec.fit]) ** 2, axis=1)
    k = int(np.argmin(fit_ms))
    held = ~rec.fit
    before = _heldout_ms(rec.omega - wt, held)
    after = _heldout_ms(rec.omega - preds[k], held)
    # the u model: the inverse dynamics on the angle's motion instead of the reported velocity
    tau = float(taus[k])
    w_true = _smooth(wt, 5)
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


def _smooth(v: np.ndarray, n: int) -> np.ndarray:
    k = np.ones(n) / n
    return np.convolve(np.pad(v, (n // 2, n - 1 - n // 2), mode="edge"), k, mode="valid")


# --- the x channel: the string and the gear ----------------------------------------------------------
def _stretch(rec) -> np.ndarray:
    """delta = theta - x/travel [rev]: how far the motor is ahead of the carriage."""
    return rec.theta - rec.x / TRAVEL_M_PER_REV


def cand_string_compliance(rec, nom, device="cpu"):
    """delta = T/k - (c/k^2) dT/dt with T the torque the string passes, i - J_m*d(omega)/dt; the
    u model: the motor's own equation, u = J_m*d(omega)/dt + k*delta + c*d(delta)/dt on the
    measured (smoothed) stretch."""
    if rec.theta is None or rec.x is None:
        return None
    delta = _stretch(rec)
    cur = rec.i if rec.i is not None else rec.u
    T_m = cur - J_MOTOR * rec.domega
    X = np.column_stack([T_m, np.gradient(T_m, rec.t) * 1e-3, np.ones(rec.n)])[None]
    _, pred = batched_lstsq(X, delta, rec.fit, device)
    held = ~rec.fit
    before = _heldout_ms(delta - np.mean(delta[rec.fit]), held)
    after = _heldout_ms(delta - pred[0], held)
    d_s = _smooth(delta, 5)
    y = rec.u - J_MOTOR * rec.domega
    Xu = np.column_stack([d_s, np.gradient(d_s, rec.t), np.ones(rec.n)])[None]
    cu, pu = batched_lstsq(Xu, y, rec.fit & rec.moving, device)
    k_, c_ = float(cu[0][0]), float(cu[0][1])
    mu = J_MOTOR * J_CARRIAGE / (J_MOTOR + J_CARRIAGE)
    f_r = math.sqrt(k_ / mu) / (2 * math.pi) if k_ > 0 else float("nan")
    zeta = c_ / (2 * mu * 2 * math.pi * f_r) if k_ > 0 else float("nan")
    params = {"resonance_Hz": f_r, "damping_ratio": zeta, "stiffness_A_per_rev": k_}
    return Fitted("string_compliance", "x", params, 2, before, after, J_MOTOR * rec.domega + pu[0])


CONTACT_HZ = (150.0, 220.0, 330.0, 500.0)
"""the gear contact's resonance with both inertias, scanned [Hz] (damping ratio CONTACT_ZETA)"""
CONTACT_ZETA = 0.7
BACKLASH_GAPS_REV = np.concatenate([[0.0], np.geomspace(2e-3, 0.1, 16)])
"""the total plays scanned [rev]"""
CONTACT_SUBSTEPS = 10
"""implicit Euler steps per sample of the contact (4 left 6 mA of error where 10 leave 2)"""
COARSE_SUBSTEPS = 5
"""... while the play and the contact's resonance are scanned"""


@njit(cache=True)
def _contact(theta, omega, dt, half_gap, k, c, F_S, F_C, omega_s, F_v, J_c, n_sub):
    """The carriage behind a gear with play, driven by the measured motor (theta [rev], omega
    [rps], linear between samples): inside the gap it coasts on its own Tustin friction and
    stops at zero; outside, a contact spring k [A/rev] and damper c [A/rps] pass the torque
    (implicit Euler, ``n_sub`` steps a sample). Returns the carriage's angle [rev], velocity
    [rps] and the torque the gear passes [A]: zero in the gap, the impact where the motor
    catches the carriage up, the carriage's inertia and friction in contact."""
    n = theta.shape[0]
    th = np.empty(n)
    w = np.empty(n)
    tau = np.zeros(n)
    tc, wc = theta[0], omega[0]
    h = dt / n_sub
    for j in range(1, n):
        acc = 0.0
        for m in range(1, n_sub + 1):
            a = m / n_sub
            tm = theta[j - 1] + a * (theta[j] - theta[j - 1])
            wm = omega[j - 1] + a * (omega[j] - omega[j - 1])
            f = 0.0
            if wc != 0.0:
                r = wc / omega_s
                f = math.copysign(F_C + ((F_S - F_C) * math.exp(-r * r) if abs(r) < 6.0 else 0.0), wc) + F_v * wc
            d = tm - tc - h * wc
            if d > half_gap or d < -half_gap:
                s = half_gap if d > 0.0 else -half_gap
                wn = (J_c * wc / h + k * (tm - tc - s) + c * wm - f) / (J_c / h + k * h + c)
                tc += h * wn
                acc += k * (tm - tc - s) + c * (wm - wn)
            else:
                wn = wc - h * f / J_c
                if wn * wc < 0.0:
                    wn = 0.0
                tc += h * wn
            wc = wn
        th[j], w[j], tau[j] = tc, wc, acc / n_sub
    th[0], w[0] = theta[0], omega[0]
    return th, w, tau


def _contact_designs(rec, nom, gaps, f_hz, n_sub: int = CONTACT_SUBSTEPS) -> tuple[np.ndarray, list]:
    """u = J_m*d(omega)/dt + s*T + b for each total play in ``gaps`` [rev], T the torque the gear
    passes (``_contact``) at a contact resonance of ``f_hz`` [Hz]: the designs and the simulations."""
    mu = J_MOTOR * J_CARRIAGE / (J_MOTOR + J_CARRIAGE)
    wr = 2.0 * math.pi * f_hz
    k, c = wr * wr * mu, 2.0 * CONTACT_ZETA * wr * mu
    sims = [
        _contact(rec.theta, rec.omega, rec.dt_s, 0.5 * g, k, c, nom.F_S_A, nom.F_C_A, nom.omega_s_rps,
                 nom.F_v_A_per_rps, J_CARRIAGE, n_sub)
        for g in gaps
    ]  # fmt: skip
    X = np.stack([np.column_stack([rec.domega, tau, np.ones(rec.n)]) for _, _, tau in sims])
    return X, sims


def cand_backlash(rec, nom, device="cpu"):
    """A contact model: the carriage simulated behind the play from the measured motor
    (``_contact``), the play and the contact's stiffness scanned (then the play refined) and
    chosen by the u model's fit. u model: the motor's equation, u = J_m*d(omega)/dt + T with T
    the torque the gear passes, zero in the gap and the impact's where the motor catches the
    carriage up (J_m, a scale on T and an offset fitted). x channel: delta = theta - theta_c +
    a*T_m + b with T_m = i - J_m*d(omega)/dt (the compliance beyond the contact model's)."""
    if rec.theta is None or rec.x is None:
        return None
    ch_u = Channel("u", rec.u, rec.moving)
    best = None
    for f_hz in CONTACT_HZ:
        X, sims = _contact_designs(rec, nom, BACKLASH_GAPS_REV, f_hz, COARSE_SUBSTEPS)
        j, _, pu = _scan(X, ch_u, rec, device)
        fit_ms = ms((pu - rec.u)[rec.fit & rec.moving])
        if best is None or fit_ms < best[0]:
            best = (fit_ms, f_hz, j)
    _, f_hz, j = best
    lo, hi = BACKLASH_GAPS_REV[max(j - 1, 0)], BACKLASH_GAPS_REV[min(j + 1, len(BACKLASH_GAPS_REV) - 1)]
    gaps = np.linspace(lo, hi, 9)
    X, sims = _contact_designs(rec, nom, gaps, f_hz)
    j, _, pu = _scan(X, ch_u, rec, device)
    gap = float(gaps[j])
    th_c = sims[j][0]
    delta = _stretch(rec)
    cur = rec.i if rec.i is not None else rec.u
    T_m = cur - J_MOTOR * rec.domega
    Xx = np.column_stack([rec.theta - th_c, T_m, np.ones(rec.n)])[None]
    coef, pred = batched_lstsq(Xx, delta, rec.fit, device)
    held = ~rec.fit
    before = _heldout_ms(delta - np.mean(delta[rec.fit]), held)
    after = _heldout_ms(delta - pred[0], held)
    contact = np.abs(rec.theta - th_c) >= 0.5 * gap * 0.999 if gap > 0 else np.ones(rec.n, dtype=bool)
    params = {"gap_rev": gap, "contact_Hz": f_hz, "contact_compliance_rev_per_A": float(coef[0][1])}
    return Fitted("backlash", "x", params, 4, before, after, pu, {"in_gap": float(np.mean(~contact))})


CANDIDATES = {
    "dynamic_friction": cand_dynamic_friction,
    "position_friction": cand_position_friction,
    "direction_asymmetry": cand_direction_asymmetry,
    "cogging": cand_cogging,
    "string_compliance": cand_string_compliance,
    "backlash": cand_backlash,
    "current_lag": cand_current_lag,
    "velocity_sensing": cand_velocity_sensing,
    "time_delay": cand_time_delay,
    "thermal_drift": cand_thermal_drift,
    "payload": cand_payload,
}
