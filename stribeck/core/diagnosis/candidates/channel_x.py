"""The candidates read on the x channel: the carriage against the motor, delta = theta -
x/travel (the string's compliance, the gear's play)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from stribeck.core.diagnosis.candidates.base import (
    J_CARRIAGE,
    J_MOTOR,
    Channel,
    Fitted,
    batched_lstsq,
    heldout_ms,
    scan,
    smooth,
)
from stribeck.core.diagnosis.data import TRAVEL_M_PER_REV, ms
from stribeck.core.friction.tustin import Tustin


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
    before = heldout_ms(delta - np.mean(delta[rec.fit]), held)
    after = heldout_ms(delta - pred[0], held)
    d_s = smooth(delta, 5)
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
    # a refit on a recording of many effects can come out negative: the carriage would gain
    # energy from its friction and diverge
    fr = Tustin.physical(nom.F_S_A, nom.F_C_A, nom.omega_s_rps, nom.F_v_A_per_rps)
    sims = [
        _contact(rec.theta, rec.omega, rec.dt_s, 0.5 * g, k, c, fr.F_S_A, fr.F_C_A, fr.omega_s_rps,
                 fr.F_v_A_per_rps, J_CARRIAGE, n_sub)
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
        j, _, pu = scan(X, ch_u, rec, device)
        fit_ms = ms((pu - rec.u)[rec.fit & rec.moving])
        if best is None or fit_ms < best[0]:
            best = (fit_ms, f_hz, j)
    _, f_hz, j = best
    lo, hi = BACKLASH_GAPS_REV[max(j - 1, 0)], BACKLASH_GAPS_REV[min(j + 1, len(BACKLASH_GAPS_REV) - 1)]
    gaps = np.linspace(lo, hi, 9)
    X, sims = _contact_designs(rec, nom, gaps, f_hz)
    j, _, pu = scan(X, ch_u, rec, device)
    gap = float(gaps[j])
    th_c = sims[j][0]
    delta = _stretch(rec)
    cur = rec.i if rec.i is not None else rec.u
    T_m = cur - J_MOTOR * rec.domega
    Xx = np.column_stack([rec.theta - th_c, T_m, np.ones(rec.n)])[None]
    coef, pred = batched_lstsq(Xx, delta, rec.fit, device)
    held = ~rec.fit
    before = heldout_ms(delta - np.mean(delta[rec.fit]), held)
    after = heldout_ms(delta - pred[0], held)
    contact = np.abs(rec.theta - th_c) >= 0.5 * gap * 0.999 if gap > 0 else np.ones(rec.n, dtype=bool)
    params = {"gap_rev": gap, "contact_Hz": f_hz, "contact_compliance_rev_per_A": float(coef[0][1])}
    return Fitted("backlash", "x", params, 4, before, after, pu, {"in_gap": float(np.mean(~contact))})
