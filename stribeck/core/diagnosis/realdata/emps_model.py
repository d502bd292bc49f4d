"""The EMPS benchmark's data and model (Janot, Gautier, Brunot 2019): one run read and checked,
the benchmark's filtered and decimated regressor, and linear-in-parameters fits by ordinary
least squares, the reference rigid model among them.

EMPS model (load side): ``tau [N] = M*ddq + Fv*dq + Fc*sign(dq) + offset`` with q [m], dq [m/s],
ddq [m/s^2], fitted by ordinary least squares on the benchmark's filtered and decimated regressor.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy import signal

from stribeck.core.diagnosis.nominal import lstsq
from stribeck.core.diagnosis.realdata.table import read_table

EMPS_COLUMNS = ("t_s", "q_ref_m", "q_meas_m", "u_cmd_V", "force_N")


@dataclass(frozen=True)
class EmpsRun:
    """One EMPS recording at 1 kHz, load side."""

    t_s: np.ndarray  # time [s]
    q_ref_m: np.ndarray  # reference position [m]
    q_m: np.ndarray  # measured position (motor encoder, load side) [m]
    u_cmd_V: np.ndarray  # controller output [V]
    force_N: np.ndarray  # motor force gtau*u_cmd_V [N]
    pulses_N: np.ndarray | None = None  # pulse signal of the validation run (already inside force_N)
    source: str = ""

    @property
    def dt_s(self) -> float:
        """Mean sample time [s]."""
        return float(np.mean(np.diff(self.t_s)))


def load_emps(path) -> EmpsRun:
    """Read ``emps_estimation_1kHz.csv`` or ``emps_validation_pulses_1kHz.csv``; raises
    :class:`stribeck.core.errors.DataError` (a ``ValueError``) on missing columns, non-finite values,
    non-increasing or uneven time, or fewer than :data:`MIN_ROWS` rows."""
    c = read_table(path, EMPS_COLUMNS)
    return EmpsRun(c["t_s"], c["q_ref_m"], c["q_meas_m"], c["u_cmd_V"], c["force_N"], c.get("pulses_N"), str(path))


# ---------------------------------------------------------------------------------------------
# the benchmark's regressor


@dataclass(frozen=True)
class EmpsRegressors:
    """Filtered signals of one run: ``fast`` holds them at the recording rate after the drop
    (keys ``t_s``, ``q_m``, ``dq_m_per_s``, ``ddq_m_per_s2``), the other arrays are decimated."""

    t_s: np.ndarray  # decimated time [s]
    q_m: np.ndarray  # decimated filtered position [m]
    dq_m_per_s: np.ndarray  # decimated velocity [m/s]
    ddq_m_per_s2: np.ndarray  # decimated acceleration [m/s^2]
    force_N: np.ndarray  # decimated measured force [N]
    X_ref: np.ndarray  # decimated reference regressor [ddq, dq, sign(dq), 1]
    fast: dict = field(repr=False)
    decimation: int = 10
    procedure: str = ""

    def decimate(self, columns: np.ndarray) -> np.ndarray:
        """Decimate regressor columns built from ``fast`` (n_fast x p) exactly as the force was."""
        return signal.decimate(np.asarray(columns, float), self.decimation, axis=0)


def emps_regressors(
    run: EmpsRun, cutoff_Hz: float = 100.0, order: int = 4, drop: int = 50, decimation: int = 10
) -> EmpsRegressors:
    """The benchmark's procedure: Butterworth low-pass on q (zero phase), central differences,
    ``drop`` samples removed at the start, every column and the force decimated by ``decimation``."""
    dt = run.dt_s
    b, a = signal.butter(order, cutoff_Hz * 2.0 * dt)
    qf = signal.filtfilt(b, a, run.q_m)
    dq = np.gradient(qf, dt)
    ddq = np.gradient(dq, dt)
    s = slice(drop, None)
    fast = {"t_s": run.t_s[s], "q_m": qf[s], "dq_m_per_s": dq[s], "ddq_m_per_s2": ddq[s]}
    dec = lambda x: signal.decimate(x, decimation, axis=0)  # noqa: E731
    procedure = (
        f"q_meas_m low-passed by a {order}th-order Butterworth at {cutoff_Hz:g} Hz, forward and backward "
        f"(scipy.signal.filtfilt); velocity and acceleration by central differences (numpy.gradient, "
        f"dt = {dt * 1e3:.4f} ms); first {drop} samples dropped; every regressor column and the force "
        f"decimated by {decimation} (scipy.signal.decimate: order-8 Chebyshev I, zero phase, cut-off "
        f"{0.8 * 0.5 / dt / decimation:g} Hz); ordinary least squares; force = gtau*u_cmd_V, pulses not added."
    )
    return EmpsRegressors(
        t_s=fast["t_s"][::decimation],
        q_m=dec(fast["q_m"]),
        dq_m_per_s=dec(fast["dq_m_per_s"]),
        ddq_m_per_s2=dec(fast["ddq_m_per_s2"]),
        force_N=dec(run.force_N[s]),
        X_ref=dec(np.column_stack(ref_columns(fast))),
        fast=fast,
        decimation=decimation,
        procedure=procedure,
    )


def regressors(run) -> EmpsRegressors:
    """``run``'s regressors (an :class:`EmpsRun` or already its :class:`EmpsRegressors`)."""
    return run if isinstance(run, EmpsRegressors) else emps_regressors(run)


# ---------------------------------------------------------------------------------------------
# linear-in-parameters models


@dataclass(frozen=True)
class LinearFit:
    """A model ``force = X(signals) @ theta`` fitted by OLS on one run; ``columns`` builds X from
    the fast signals of any run, so the same code scores it anywhere."""

    name: str
    param_names: tuple[str, ...]
    theta: np.ndarray
    theta_std: np.ndarray  # sqrt(diag(sigma^2 (X'X)^-1)), sigma^2 = SSE/(n-p)
    columns: Callable[[dict], list] = field(repr=False)
    hyper: dict = field(default_factory=dict)  # fixed non-linear settings (with units in the key)
    condition_number: float = math.nan
    relative_error: float = math.nan  # ||tau - tau_hat|| / ||tau|| on the fitted run
    error_std_N: float = math.nan

    @property
    def params(self) -> dict[str, float]:
        return {n: float(v) for n, v in zip(self.param_names, self.theta, strict=True)}

    @property
    def params_std(self) -> dict[str, float]:
        return {n: float(v) for n, v in zip(self.param_names, self.theta_std, strict=True)}


def ols(name, param_names, columns, reg: EmpsRegressors, hyper=None) -> LinearFit:
    """``columns(reg.fast)``, decimated, fitted to the force by ordinary least squares."""
    X = reg.decimate(np.column_stack(columns(reg.fast)))
    y = reg.force_N
    theta, cov, _ = lstsq(X, y)
    e = y - X @ theta
    n, p = X.shape
    s2 = float(e @ e) / (n - p)
    std = np.sqrt(np.diag(cov))
    rel = float(np.linalg.norm(e) / np.linalg.norm(y))
    cond = float(np.linalg.cond(X))
    return LinearFit(name, tuple(param_names), theta, std, columns, dict(hyper or {}), cond, rel, math.sqrt(s2))


def force_error(model, run) -> float:
    """Relative force error ``||tau - tau_hat|| / ||tau||`` (fraction) of a fitted model on a run
    (an :class:`EmpsRun` or its :class:`EmpsRegressors`), by the benchmark's procedure."""
    model = getattr(model, "model", model)
    reg = regressors(run)
    X = reg.decimate(np.column_stack(model.columns(reg.fast)))
    return float(np.linalg.norm(reg.force_N - X @ model.theta) / np.linalg.norm(reg.force_N))


REF_NAMES = ("M_kg", "Fv_Nspm", "Fc_N", "offset_N")


def ref_columns(s: dict) -> list:
    """The reference model's regressor columns [ddq, dq, sign(dq), 1] on the signals ``s``."""
    dq = s["dq_m_per_s"]
    return [s["ddq_m_per_s2"], dq, np.sign(dq), np.ones_like(dq)]


@dataclass(frozen=True)
class ReferenceFit:
    """The benchmark's rigid model fitted on one run: parameters with standard deviations."""

    M_kg: float  # moving mass [kg]
    Fv_Nspm: float  # viscous friction [N s/m]
    Fc_N: float  # Coulomb friction [N]
    offset_N: float  # force offset [N]
    M_kg_std: float
    Fv_Nspm_std: float
    Fc_N_std: float
    offset_N_std: float
    condition_number: float
    relative_error: float  # fraction
    error_std_N: float  # residual standard deviation [N]
    procedure: str
    model: LinearFit = field(repr=False)


def fit_emps_reference(run) -> ReferenceFit:
    """OLS of ``tau = M*ddq + Fv*dq + Fc*sign(dq) + offset`` by the benchmark's procedure."""
    reg = regressors(run)
    m = ols("reference", REF_NAMES, ref_columns, reg)
    th, sd = m.theta, m.theta_std
    return ReferenceFit(
        *map(float, th), *map(float, sd), m.condition_number, m.relative_error, m.error_std_N, reg.procedure, m
    )
