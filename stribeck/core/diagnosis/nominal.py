"""Step 1: re-identify the nominal model on the recording, and the gap metric.

Inverse dynamics on the measured motion: u = J'*d(omega)/dt + F(omega) + offset, with the
datasheet's Tustin curve F(omega) = [F_C + (F_S - F_C)*exp(-(omega/omega_s)^2)]*sgn(omega) +
F_v*omega. J' stays at the datasheet's value (a J' that the data put more than 10 % away is
the ``payload`` effect, tested as a candidate, not absorbed here). Linear in F_S - F_C, F_C,
F_v and the offset; omega_s by a scan and a golden-section refinement (variable projection).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from stribeck.core.diagnosis import data
from stribeck.core.diagnosis.data import Recording, ms
from stribeck.core.errors import DataError
from stribeck.core.params import NOMINAL_FRICTION, NOMINAL_RIG

J_PRIME = NOMINAL_RIG.J_prime_A_per_rps2


def friction_columns(omega: np.ndarray, omega_s: float) -> np.ndarray:
    """Regressors of the symmetric Tustin curve + offset: [Stribeck, Coulomb, viscous, 1]."""
    s = np.sign(omega)
    return np.column_stack([s * np.exp(-((omega / omega_s) ** 2)), s, omega, np.ones_like(omega)])


def lstsq(X: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Ordinary least squares: (coefficients, covariance sigma^2 (X'X)^-1, residual MS)."""
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    r = y - X @ coef
    dof = max(1, len(y) - X.shape[1])
    s2 = float(r @ r) / dof
    try:
        cov = s2 * np.linalg.inv(X.T @ X)
    except np.linalg.LinAlgError:
        cov = np.full((X.shape[1], X.shape[1]), np.nan)
    return coef, cov, float(np.mean(r * r))


@dataclass(frozen=True)
class NominalFit:
    F_S_A: float
    F_C_A: float
    omega_s_rps: float
    F_v_A_per_rps: float
    offset_A: float
    std: dict
    """one-sigma uncertainties of the above (white-residual formula, inflated by the residual's
    correlation time so neighbouring samples are not counted as independent)"""
    J_prime_free_A_per_rps2: float
    """J' when it is fitted too [A per rps/s]"""
    J_prime_free_std: float

    def coef(self) -> np.ndarray:
        return np.array([self.F_S_A - self.F_C_A, self.F_C_A, self.F_v_A_per_rps, self.offset_A])

    def predict(self, omega: np.ndarray, domega: np.ndarray, J: float = J_PRIME) -> np.ndarray:
        """u_hat [A] on the motion (omega [rps], d omega/dt [rps/s])."""
        return J * domega + friction_columns(omega, self.omega_s_rps) @ self.coef()

    def to_json(self) -> dict:
        return {
            "F_S_A": self.F_S_A,
            "F_C_A": self.F_C_A,
            "omega_s_rps": self.omega_s_rps,
            "F_v_A_per_rps": self.F_v_A_per_rps,
            "offset_A": self.offset_A,
            "std": self.std,
            "J_prime_A_per_rps2": J_PRIME,
            "J_prime_free_A_per_rps2": self.J_prime_free_A_per_rps2,
            "J_prime_free_std": self.J_prime_free_std,
            "fitted_above_rps": data.STANDSTILL_RPS,
            "steady_from_rps": data.SLOW_RPS,
        }


DATASHEET = NominalFit(
    NOMINAL_FRICTION.F_S_A,
    NOMINAL_FRICTION.F_C_A,
    NOMINAL_FRICTION.omega_s_rps,
    NOMINAL_FRICTION.F_v_A_per_rps,
    0.0,
    {},
    J_PRIME,
    0.0,
)


def correlation_samples(r: np.ndarray) -> float:
    """Samples per independent one in residual ``r``: 1 + 2 * (sum of its autocorrelation up
    to the first zero crossing)."""
    r = r - r.mean()
    if r.size < 4 or not np.any(r):
        return 1.0
    f = np.fft.rfft(r, 2 * r.size)
    ac = np.fft.irfft(f * np.conj(f))[: min(r.size, 2000)]
    ac = ac / ac[0]
    first_neg = int(np.argmax(ac <= 0)) if np.any(ac <= 0) else len(ac)
    return float(max(1.0, 1.0 + 2.0 * ac[1:first_neg].sum()))


STRIBECK_MAX_A = NOMINAL_RIG.i_max_A
"""the largest |F_S - F_C| a refit may take [A]: the amplifier's limit. An omega_s well below the
slowest fitted speed leaves the Stribeck column all but zero there, and least squares can then
put an amplitude of 1e7 A on it (a backlash probe of a fresh seed: F_S -2.9e7 A at omega_s
0.059 rps, fitting the impacts next to standstill), whose prediction at standstill the
metric's low-pass then spreads over the moving samples."""


def _vp_ms(omega_s: float, w: np.ndarray, y: np.ndarray) -> float:
    coef, _, ms_ = lstsq(friction_columns(w, omega_s), y)
    return ms_ if abs(coef[0]) <= STRIBECK_MAX_A else math.inf


def fit_nominal(rec: Recording, sel: np.ndarray, omega: np.ndarray | None = None) -> NominalFit:
    """Re-identify F_S, F_C, omega_s, F_v and the offset on the samples ``sel``."""
    w = rec.omega if omega is None else omega
    dw = rec.domega if omega is None else np.gradient(w, rec.t)
    m = sel & data.moving_mask(w, rec.rate_hz, guard=0)
    if np.count_nonzero(m) < 50:  # a rig that stands still says nothing of its friction curve
        raise DataError(f"{int(np.count_nonzero(m))} moving samples to re-identify the friction curve on")
    wm, y = w[m], rec.u[m] - J_PRIME * dw[m]
    grid = np.geomspace(0.03, 3.0, 25)
    k = int(np.argmin([_vp_ms(g, wm, y) for g in grid]))
    lo, hi = math.log(grid[max(0, k - 1)]), math.log(grid[min(len(grid) - 1, k + 1)])
    for _ in range(30):  # golden section on log(omega_s)
        a, b = hi - 0.618 * (hi - lo), lo + 0.618 * (hi - lo)
        if _vp_ms(math.exp(a), wm, y) < _vp_ms(math.exp(b), wm, y):
            hi = b
        else:
            lo = a
    omega_s = math.exp(0.5 * (lo + hi))
    X = friction_columns(wm, omega_s)
    coef, _, _ = lstsq(X, y)
    r = y - X @ coef
    infl = correlation_samples(r)
    # full Jacobian (omega_s included): F_S and omega_s are strongly correlated
    dws = coef[0] * X[:, 0] * 2.0 * wm**2 / omega_s**3
    Jf = np.column_stack([X, dws])
    s2 = float(r @ r) / max(1, len(r) - 5)
    try:
        cov = s2 * np.linalg.inv(Jf.T @ Jf) * infl
    except np.linalg.LinAlgError:
        cov = np.full((5, 5), np.nan)
    sd = np.sqrt(np.maximum(np.diag(cov), 0))
    fs_sd = math.sqrt(max(cov[0, 0] + cov[1, 1] + 2 * cov[0, 1], 0.0))
    Xj = np.column_stack([dw[m], friction_columns(wm, omega_s)])
    cj, covj, _ = lstsq(Xj, rec.u[m])
    return NominalFit(
        F_S_A=float(coef[0] + coef[1]),
        F_C_A=float(coef[1]),
        omega_s_rps=omega_s,
        F_v_A_per_rps=float(coef[2]),
        offset_A=float(coef[3]),
        std={
            "F_S_A": fs_sd,
            "F_C_A": float(sd[1]),
            "omega_s_rps": float(sd[4]),
            "F_v_A_per_rps": float(sd[2]),
            "offset_A": float(sd[3]),
        },
        J_prime_free_A_per_rps2=float(cj[0]),
        J_prime_free_std=float(math.sqrt(max(covj[0, 0], 0) * infl)),
    )


def gap_ms(rec: Recording, u_hat: np.ndarray, held_out: bool = True) -> float:
    """The gap metric: mean square of u - u_hat [A^2] (low-passed, :func:`data.metric_residual`)
    over the moving, held-out samples."""
    sel = rec.moving & (~rec.fit if held_out else rec.fit)
    return ms(data.metric_residual(rec, rec.u - u_hat)[sel])
