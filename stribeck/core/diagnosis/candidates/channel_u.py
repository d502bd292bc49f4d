"""The candidates read on the u channel: the current residual u - u_hat of the inverse
dynamics (friction shapes, cogging, inertia, drift, bristles)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from stribeck.core.diagnosis.candidates.base import (
    J_CARRIAGE,
    Channel,
    Designs,
    Fitted,
    base_design,
    batched_lstsq,
    scan_extra,
    u_channel,
    u_ms,
)
from stribeck.core.diagnosis.nominal import J_PRIME, NominalFit


def _levels(omega: np.ndarray, nom: NominalFit) -> np.ndarray:
    """|Coulomb + Stribeck| part of the fitted curve at omega, signed [A]."""
    return np.sign(omega) * (nom.F_C_A + (nom.F_S_A - nom.F_C_A) * np.exp(-((omega / nom.omega_s_rps) ** 2)))


def _u_fitted(name, rec, nom, extra_cols, params_of, n_params, device, base=None, y=None) -> Fitted:
    """A u-channel candidate whose extra regressors form a grid (B x N x q)."""
    ch = u_channel(rec) if y is None else Channel("u", y, rec.moving)
    B0 = base_design(rec, nom) if base is None else base
    k, coef, pred, base_pred = scan_extra(B0, extra_cols, ch, rec, device)
    held = ~rec.fit & ch.sel
    u_hat = rec.u - (ch.y - pred)
    columns = extra_cols[k]
    correction = columns @ coef[-columns.shape[1] :] if name != "dynamic_friction" else None
    return Fitted(
        name,
        "u",
        params_of(k, coef),
        n_params,
        u_ms(rec, ch.y - base_pred, held),
        u_ms(rec, ch.y - pred, held),
        u_hat,
        {"grid_index": k, "correction": correction, "columns": columns},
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
        with np.errstate(divide="ignore", invalid="ignore"):  # a level fitted at zero has no ratio
            ratios = np.array([fc_up / fc_down, up[0] / down[0], up[1] / down[1]])
        finite = ratios[np.isfinite(ratios)]
        ratio = float(np.mean(finite) - 1.0) if finite.size else math.nan
        return {
            "ratio": abs(ratio) if ratio >= 0 else abs(1.0 / (1.0 + ratio) - 1.0),
            "direction": (1 if ratio >= 0 else -1) if math.isfinite(ratio) else None,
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
    f.channel_before = u_ms(rec, ch.y - pred, ~rec.fit & ch.sel)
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
    waves = np.geomspace(0.04, 0.25, 28)
    lo, hi = np.percentile(x, [1, 99])
    centers = np.linspace(lo, hi, 24)
    widths = np.array([0.01, 0.015, 0.02, 0.025, 0.035])
    grid = [("sine", lam) for lam in waves] + [("bump", c, wd) for c in centers for wd in widths]
    best = grid[scan_extra(base_design(rec, nom), _stroke_designs(x, lev, grid), u_channel(rec), rec, device)[0]]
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

    return _u_fitted("position_friction", rec, nom, _stroke_designs(x, lev, fine), params, 4, device)


def _stroke_designs(x: np.ndarray, lev: np.ndarray, grid: list) -> Designs:
    """The extra columns of each grid point (N x 2): level times sin and cos of 2 pi x /
    wavelength, or level times a raised-cosine bump and a zero column (x [m], lev [A])."""

    def make(b: int) -> np.ndarray:
        p = grid[b]
        if p[0] == "sine":
            a = 2 * np.pi * x / p[1]
            return np.column_stack([lev * np.sin(a), lev * np.cos(a)])
        d = x - p[1]
        bump = np.where(np.abs(d) < p[2] / 2, 0.5 * (1 + np.cos(2 * np.pi * d / p[2])), 0.0)
        return np.column_stack([lev * bump, np.zeros_like(x)])

    return Designs(len(grid), make)


def cand_cogging(rec, nom, device="cpu"):
    """A ripple sin/cos(2 pi n theta) per motor rev. Its apparent amplitude and phase may change
    with the ripple's frequency n*omega (the 1 kHz inverse dynamics delays and attenuates a
    ripple that lasts a few samples), so the columns come again times p = n*omega*dt and p^2."""
    if rec.theta is None:
        return None
    ns = np.arange(1, 41)

    def make(k: int) -> np.ndarray:
        ph, p = 2 * np.pi * ns[k] * rec.theta, ns[k] * rec.omega * rec.dt_s
        s, c = np.sin(ph), np.cos(ph)
        return np.column_stack([s, c, s * p, c * p, s * p * p, c * p * p])

    extra = Designs(len(ns), make)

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
    extra = Designs(len(lug), lambda k: np.column_stack([lug[k], rec.omega, np.ones(rec.n)]))
    B0 = np.zeros((rec.n, 0)) if rec.known is None else rec.known

    def params(k, c):
        return {"sigma0_A_per_rev": float(sigmas[k]), "level_scale": float(c[-3])}

    f = _u_fitted("dynamic_friction", rec, nom, extra, params, 2, device, base=B0)
    # "before" is the static model, fitted the same way
    ch = u_channel(rec)
    base_pred = batched_lstsq(base_design(rec, nom)[None], ch.y, rec.fit & ch.sel, device)[1][0]
    f.channel_before = u_ms(rec, ch.y - base_pred, ~rec.fit & ch.sel)
    return f
