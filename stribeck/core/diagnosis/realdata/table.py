"""Diagnosis on measured drives: the EMPS benchmark (Janot, Gautier, Brunot 2019), the HSM150
torque-step runs and one rack-and-pinion stroke. Pure functions; the data layout is described
in ``shared/data/real/*/README.md``.

EMPS model (load side): ``tau [N] = M*ddq + Fv*dq + Fc*sign(dq) + offset`` with q [m], dq [m/s],
ddq [m/s^2], fitted by ordinary least squares on the benchmark's filtered and decimated regressor.
Candidate extra effects are fitted on the estimation run only and scored on a second run.
"""

from __future__ import annotations

import csv
import gzip
import io
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import optimize, signal

from stribeck.core.diagnosis.nominal import lstsq
from stribeck.core.diagnosis.remainder import MIN_TERM_SHRINK, lagged, scaled, sparse_terms
from stribeck.core.errors import DataError

EMPS_COLUMNS = ("t_s", "q_ref_m", "q_meas_m", "u_cmd_V", "force_N")
MIN_ROWS = 1000  # 1 s at 1 kHz: filtfilt, the 50-sample drop and decimation by 10 need far fewer

# Janot, Gautier, Brunot, "Data Set and Reference Models of EMPS" (2019), IDIM-LS; see emps/README.md
REFERENCE_FIGURES = {
    "source": "Janot, Gautier, Brunot, Data Set and Reference Models of EMPS, NL benchmark workshop 2019",
    "M_kg": 95.1089,
    "M_kg_std": 0.1085,
    "Fv_Nspm": 203.5034,
    "Fv_Nspm_std": 1.1460,
    "Fc_N": 20.3935,
    "Fc_N_std": 0.1012,
    "offset_N": -3.1648,
    "offset_N_std": 0.0444,
    "condition_number": 25.99,
    "relative_error": 0.0408,
    "validation_relative_error": 0.0598,
    "direction_asymmetry": {
        "M_kg": 95.1540,
        "Fv_pos_Nspm": 166.7061,
        "Fc_pos_N": 20.1440,
        "Fv_neg_Nspm": 240.4236,
        "Fc_neg_N": 20.6277,
        "relative_error": 0.0311,
        "condition_number": 26.02,
    },
}

SIGNIFICANT_SHRINK = 0.05  # an effect counts when it removes >= 5 % of the held-out mean square error


# ---------------------------------------------------------------------------------------------
# reading


def _read_table(path, required: tuple[str, ...], min_rows: int = MIN_ROWS, uniform: bool = True) -> dict:
    """Read a headed numeric CSV (``.gz`` allowed) into ``{column: float array}`` and check it:
    required columns present, enough rows, all values finite, ``t_s`` strictly increasing and
    (``uniform``) evenly sampled within 1 %."""
    path = Path(path)
    try:
        raw = gzip.open(path, "rt") if path.suffix == ".gz" else open(path)  # noqa: SIM115
        with raw:
            text = raw.read()
    except (OSError, UnicodeDecodeError, EOFError) as exc:
        raise DataError(f"cannot read recording {path}: {exc}") from None
    lines = text.lstrip("\ufeff").splitlines()
    if not lines:
        raise DataError(f"{path}: empty file")
    header = [h.strip() for h in next(csv.reader([lines[0]]))]
    missing = [c for c in required if c not in header]
    if missing:
        raise DataError(f"{path}: missing column(s) {', '.join(missing)} (have {', '.join(header)})")
    body = [ln for ln in lines[1:] if ln.strip()]
    if len(body) < min_rows:
        raise DataError(f"{path}: {len(body)} data rows, need at least {min_rows} (truncated file?)")
    try:
        data = np.loadtxt(io.StringIO("\n".join(body)), delimiter=",", ndmin=2)
    except ValueError as exc:
        raise DataError(f"{path}: malformed data rows (truncated line?): {exc}") from None
    if data.shape[1] != len(header):
        raise DataError(f"{path}: {data.shape[1]} values per row for {len(header)} columns")
    cols = {h: data[:, j] for j, h in enumerate(header)}
    for c in required:
        bad = np.flatnonzero(~np.isfinite(cols[c]))
        if bad.size:
            raise DataError(f"{path}: column {c} has {bad.size} non-finite value(s), first at data row {bad[0] + 1}")
    if "t_s" in required:
        dt = np.diff(cols["t_s"])
        bad = np.flatnonzero(dt <= 0)
        if bad.size:
            raise DataError(f"{path}: time t_s is not strictly increasing (repeated or backwards at row {bad[0] + 2})")
        med = float(np.median(dt))
        if uniform and np.max(np.abs(dt - med)) > 0.01 * med:
            raise DataError(f"{path}: uneven sampling (dt {dt.min():.3g} .. {dt.max():.3g} s)")
    return cols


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
    c = _read_table(path, EMPS_COLUMNS)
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
        X_ref=dec(np.column_stack(_ref_columns(fast))),
        fast=fast,
        decimation=decimation,
        procedure=procedure,
    )


def _regressors(run) -> EmpsRegressors:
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


def _ols(name, param_names, columns, reg: EmpsRegressors, hyper=None) -> LinearFit:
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
    reg = _regressors(run)
    X = reg.decimate(np.column_stack(model.columns(reg.fast)))
    return float(np.linalg.norm(reg.force_N - X @ model.theta) / np.linalg.norm(reg.force_N))


REF_NAMES = ("M_kg", "Fv_Nspm", "Fc_N", "offset_N")


def _ref_columns(s: dict) -> list:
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
    reg = _regressors(run)
    m = _ols("reference", REF_NAMES, _ref_columns, reg)
    th, sd = m.theta, m.theta_std
    return ReferenceFit(
        *map(float, th), *map(float, sd), m.condition_number, m.relative_error, m.error_std_N, reg.procedure, m
    )


# ---------------------------------------------------------------------------------------------
# candidate extra effects: (name, parameter names, columns(signals, **hyper), hyper grid)


def _asym_columns(s):
    dq = s["dq_m_per_s"]
    pos, neg = np.maximum(dq, 0.0), np.minimum(dq, 0.0)
    return [s["ddq_m_per_s2"], pos, np.sign(pos), neg, np.sign(neg)]


def _stribeck_columns(s, vs_m_per_s):
    dq = s["dq_m_per_s"]
    return [*_ref_columns(s), np.sign(dq) * np.exp(-((dq / vs_m_per_s) ** 2))]


def _position_columns(s, q0_m, stroke_m, harmonics):
    sg = np.sign(s["dq_m_per_s"])
    cols = _ref_columns(s)
    for k in range(1, harmonics + 1):
        w = 2.0 * np.pi * k * (s["q_m"] - q0_m) / stroke_m
        cols += [sg * np.cos(w), sg * np.sin(w), np.cos(w), np.sin(w)]
    return cols


def _dahl_state(q_m: np.ndarray, x0_m: float) -> np.ndarray:
    """Dahl friction state in [-1, 1]: after each reversal it approaches sign(dq) as
    1 - exp(-travel/x0) (travel [m]), i.e. friction builds up over a presliding distance x0."""
    z = np.empty_like(q_m)
    zk = 0.0
    steps = np.diff(q_m, prepend=q_m[0]).tolist()
    for k, d in enumerate(steps):
        if d != 0.0:
            sk = 1.0 if d > 0.0 else -1.0
            zk = sk + (zk - sk) * math.exp(-abs(d) / x0_m)
        z[k] = zk
    return z


def _dahl_columns(s, x0_m):
    return [*_ref_columns(s), _dahl_state(s["q_m"], x0_m)]


def _tanh_columns(s, v0_m_per_s):
    dq = s["dq_m_per_s"]
    return [s["ddq_m_per_s2"], dq, np.tanh(dq / v0_m_per_s), np.ones_like(dq)]


def _drift_columns(s):
    dq, t = s["dq_m_per_s"], s["t_s"]
    return [*_ref_columns(s), t * dq, t * np.sign(dq)]


HARMONICS = 3  # wavelengths stroke/1, /2, /3 (about 25, 12, 8 cm): fixed beforehand, not tuned


def _candidates(est: EmpsRegressors) -> list[tuple[str, tuple, Callable, list[dict], str]]:
    q = est.fast["q_m"]
    q0, stroke = float(q.min()), float(q.max() - q.min())
    pos_names = [f"{p}{k}_N" for k in range(1, HARMONICS + 1) for p in ("Fc_cos", "Fc_sin", "F_cos", "F_sin")]
    return [
        (
            "direction_asymmetry",
            ("M_kg", "Fv_pos_Nspm", "Fc_pos_N", "Fv_neg_Nspm", "Fc_neg_N"),
            _asym_columns,
            [{}],
            "benchmark section 4.2: Coulomb and viscous per direction, no offset (Fc_neg_N is a magnitude)",
        ),
        (
            "stribeck_curve",
            (*REF_NAMES, "Fs_N"),
            _stribeck_columns,
            [{"vs_m_per_s": v} for v in (0.005, 0.01, 0.02, 0.03, 0.05)],
            "reference + Fs*sign(dq)*exp(-(dq/vs)^2); vs chosen on the estimation run",
        ),
        (
            "position_friction",
            (*REF_NAMES, *pos_names),
            _position_columns,
            [{"q0_m": q0, "stroke_m": stroke, "harmonics": HARMONICS}],
            f"reference + {HARMONICS} Fourier harmonics along the stroke, signed (Coulomb level) and unsigned "
            "(per-direction difference, or any position-dependent force)",
        ),
        (
            "dynamic_friction",
            (*REF_NAMES, "Fd_N"),
            _dahl_columns,
            [{"x0_m": x} for x in (1e-5, 3e-5, 1e-4, 3e-4, 1e-3)],
            "reference + Fd*z, z a Dahl state building up over a presliding distance x0 after each reversal; "
            "x0 chosen on the estimation run",
        ),
        (
            "smooth_sign",
            REF_NAMES,
            _tanh_columns,
            [{"v0_m_per_s": v} for v in (5e-4, 1e-3, 2e-3, 5e-3, 1e-2)],
            "sign(dq) replaced by tanh(dq/v0); v0 chosen on the estimation run",
        ),
        (
            "thermal_drift",
            (*REF_NAMES, "dFv_dt_Nspm_per_s", "dFc_dt_N_per_s"),
            _drift_columns,
            [{}],
            "reference + viscous and Coulomb levels changing linearly with time since the start of the run",
        ),
    ]


def fit_emps_effects(est) -> list[tuple[LinearFit, str]]:
    """Fit every candidate effect on the estimation run (grid settings chosen there by its own
    relative error); returns ``(fit, description)`` pairs."""
    reg = _regressors(est)
    out = []
    for name, names, cols, grid, text in _candidates(reg):
        fits = [_ols(name, names, (lambda s, c=cols, h=h: c(s, **h)), reg, h) for h in grid]
        out.append((min(fits, key=lambda f: f.relative_error), text))
    return out


# ---------------------------------------------------------------------------------------------
# the remainder: what the found effect leaves, in named physical terms

REMAINDER_SPLIT = 0.7
"""the remainder's terms are chosen on this first part of the estimation run, their number on
the rest of it; the held-out run only scores them"""
LOW_SPEED_M_PER_S = 0.02
"""the speed over which the low-speed friction term falls [m/s]"""
EMPS_LAGS_MS = (2, 5, 10, 20)
"""lags of the acceleration and speed in the remainder's library [ms]"""


def emps_library(s: dict, q0_m: float, stroke_m: float) -> list[tuple[str, str, str, np.ndarray]]:
    """The named terms of the remainder on the fast signals ``s``: (term, variable, unit of its
    coefficient, column [N per unit])."""
    q, dq, ddq, t = s["q_m"], s["dq_m_per_s"], s["ddq_m_per_s2"], s["t_s"] - s["t_s"][0]
    dt = float(np.mean(np.diff(s["t_s"])))
    sg, qc = np.sign(dq), q - q0_m - 0.5 * stroke_m
    jerk = np.gradient(ddq, dt)
    out = [
        ("x", "position", "N per m of travel, both directions", qc),
        ("x^2", "position", "N per m^2 of travel, both directions", qc**2),
        ("sign(dq)*x", "position", "N per m of travel, against the motion", sg * qc),
        ("dq*|dq|", "speed", "N per (m/s)^2 (a drag growing with the square of the speed)", dq * np.abs(dq)),
        ("dq^3", "speed", "N per (m/s)^3", dq**3),
        ("sign(dq)*sqrt|dq|", "speed", "N per sqrt(m/s), against the motion", sg * np.sqrt(np.abs(dq))),
        (
            f"sign(dq)*exp(-|dq|/{LOW_SPEED_M_PER_S:g} m/s)",
            "speed",
            f"N at low speed (falling over {LOW_SPEED_M_PER_S:g} m/s), against the motion",
            sg * np.exp(-np.abs(dq) / LOW_SPEED_M_PER_S),
        ),
        ("t", "time", "N per s, both directions", t),
        ("t*dq", "time", "N per (m/s) per s (viscous drift)", t * dq),
        ("t*sign(dq)", "time", "N per s, against the motion (Coulomb drift)", t * sg),
        ("jerk", "acceleration", "kg s (force leading the acceleration: a lag of c/M, the drive's compliance)", jerk),
    ]
    for lag in EMPS_LAGS_MS:
        n = max(1, round(lag * 1e-3 / dt))
        out.append((f"ddq(t-{lag} ms)", "acceleration", f"kg, {lag} ms late", lagged(ddq, n)))
        out.append((f"dq(t-{lag} ms)", "speed", f"N s/m, {lag} ms late", lagged(dq, n)))
    for k in (1, 2, 3):
        w = 2.0 * np.pi * k * (q - q0_m) / stroke_m
        out.append((f"cos({k} x 2pi/stroke)", "position", f"N along the stroke, {k} period(s) over it", np.cos(w)))
        out.append((f"sin({k} x 2pi/stroke)", "position", f"N along the stroke, {k} period(s) over it", np.sin(w)))
    return out


def fit_emps_remainder(base: LinearFit, est, val=None) -> dict:
    """The remainder of ``base`` (the found effect, or the reference) on the estimation run: a
    sparse set of library terms by orthogonal matching pursuit (scikit-learn), chosen on its
    first REMAINDER_SPLIT and their number on the rest (the sparsest within KEEP_WITHIN of the
    best; each kept term closes at least MIN_TERM_SHRINK as it enters), then refitted together
    with ``base``'s columns on the whole estimation run. With ``val``, the force error of
    ``base`` plus the remainder on that held-out run."""
    reg = _regressors(est)
    q = reg.fast["q_m"]
    q0, stroke = float(q.min()), float(q.max() - q.min())
    lib = emps_library(reg.fast, q0, stroke)
    X = reg.decimate(np.column_stack([c for *_, c in lib]))
    B = reg.decimate(np.column_stack(base.columns(reg.fast)))
    y = reg.force_N - B @ base.theta
    cut = int(REMAINDER_SPLIT * y.size)
    Z, _ = scaled(X, np.arange(y.size) < cut)
    sp = sparse_terms(Z[:cut], y[:cut], Z[cut:], y[cut:])
    keep = [] if sp is None else sp.keep
    names = [lib[j][0] for j in keep]

    def columns(s, base_columns=base.columns, picks=tuple(keep)):
        terms = emps_library(s, q0, stroke)
        return [*base_columns(s), *(terms[j][3] for j in picks)]

    fit = _ols(f"{base.name} + remainder", (*base.param_names, *names), columns, reg)
    terms = []
    for j, name in zip(keep, names, strict=True):
        _, variable, unit, _ = lib[j]
        coef_j = fit.params[name]
        entry = {"term": name, "variable": variable, "coefficient": coef_j, "unit": unit}
        entry["text"] = f"{coef_j:.4g} {unit}"
        if name == "jerk":
            lag_ms = 1e3 * coef_j / fit.params.get("M_kg", math.nan)
            entry["text"] += f": {lag_ms:.2f} ms"
        terms.append(entry)
    out = {
        "base": base.name,
        "terms": terms,
        "library_size": len(lib),
        "estimation_force_error": fit.relative_error,
        "choice": f"OMP on the first {REMAINDER_SPLIT:.0%} of the estimation run, the number of terms on the "
        f"rest of it; refitted with {base.name}'s columns on the whole estimation run; the held-out run scores only",
        "model": fit,
    }
    if val is not None:
        out["heldout_force_error"] = force_error(fit, val)
        out["heldout_force_error_base"] = force_error(base, val)
        for m, entry in enumerate(terms, 1):  # as the terms entered, each refitted on the estimation run
            part = _ols("part", (*base.param_names, *names[:m]), lambda s, m=m: columns(s)[: len(base.theta) + m], reg)
            entry["heldout_force_error_with_it"] = force_error(part, val)
    return out


def _floats(d: dict) -> dict:
    return {k: (float(v) if isinstance(v, int | float | np.floating) else v) for k, v in d.items()}


def diagnose_emps(est_path, validate_path=None) -> dict:
    """Reference fit, candidate effects and (with ``validate_path``) their scores on a held-out
    run, as a JSON-serialisable dict; relative errors are fractions."""
    est = emps_regressors(load_emps(est_path))
    ref = fit_emps_reference(est)
    val = emps_regressors(load_emps(validate_path)) if validate_path is not None else None
    before = force_error(ref, val) if val is not None else None
    effects = []
    fits = {}
    for fit, text in fit_emps_effects(est):
        fits[fit.name] = fit
        est_shrink = 1.0 - (fit.relative_error / ref.relative_error) ** 2
        entry = {
            "name": fit.name,
            "description": text,
            "params": fit.params,
            "params_std": fit.params_std,
            "settings": _floats(fit.hyper),
            "condition_number": fit.condition_number,
            "estimation_relative_error": fit.relative_error,
            "estimation_shrink": est_shrink,
            "heldout_force_error": None,
            "heldout_shrink": None,
        }
        if val is not None:
            after = force_error(fit, val)
            entry["heldout_force_error"] = after
            entry["heldout_shrink"] = 1.0 - (after / before) ** 2
        entry["score"] = entry["heldout_shrink"] if val is not None else est_shrink
        entry["significant"] = bool(entry["score"] >= SIGNIFICANT_SHRINK)
        effects.append(entry)
    effects.sort(key=lambda e: e["score"], reverse=True)
    top = effects[0] if effects and effects[0]["score"] > 0 else None
    nominal = {
        "M_kg": ref.M_kg,
        "Fv_Nspm": ref.Fv_Nspm,
        "Fc_N": ref.Fc_N,
        "offset_N": ref.offset_N,
        "M_kg_std": ref.M_kg_std,
        "Fv_Nspm_std": ref.Fv_Nspm_std,
        "Fc_N_std": ref.Fc_N_std,
        "offset_N_std": ref.offset_N_std,
        "relative_error": ref.relative_error,
        "error_std_N": ref.error_std_N,
        "condition_number": ref.condition_number,
        "n_samples": int(est.force_N.size),
        "procedure": ref.procedure,
    }
    out = {
        "dataset": "EMPS (Janot, Gautier, Brunot 2019)",
        "nominal": nominal,
        "effects": effects,
        "top_effect": top["name"] if top else None,
        "score": "heldout_shrink = 1 - MS_after/MS_before of the force error on the held-out run"
        if val is not None
        else "estimation_shrink = 1 - MS_after/MS_before on the estimation run (no held-out run given)",
        "significance": f"score >= {SIGNIFICANT_SHRINK}",
        "reference_figures": REFERENCE_FIGURES,
    }
    base = fits[top["name"]] if top and top["significant"] else ref.model
    rem = fit_emps_remainder(base, est, val)
    rem.pop("model")
    out["remainder"] = rem
    if val is not None:
        refit = fit_emps_reference(val)
        out["validation"] = {
            "force_error_before": before,
            "force_error_after": top["heldout_force_error"] if top else before,
            "top_effect": out["top_effect"],
            "reference_refit_on_validation": {
                n: float(getattr(refit, n)) for n in (*REF_NAMES, "relative_error", "condition_number")
            },
            "note": "parameters are fitted on the estimation run only; the held-out run only ranks the "
            "candidates; the refit on the validation run is shown for comparison and used for nothing",
        }
    return out


# ---------------------------------------------------------------------------------------------
# HSM150: open-loop torque steps of a servo motor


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


def named_remainder(library: list[tuple[str, str, str, np.ndarray]], y: np.ndarray, fit, held, unit: str) -> dict:
    """The remainder of a measured drive's residual ``y`` [``unit``]: the sparse set of the
    named terms ``library`` ((term, variable, unit of the coefficient, column)) chosen on the
    samples ``fit`` and scored on ``held`` (:func:`stribeck.core.diagnosis.remainder.sparse_terms`), each
    with its coefficient and its held-out shrink; ``finds`` says it in a sentence."""
    X = np.column_stack([c for *_, c in library])
    Z, scale = scaled(X, fit)
    sp = sparse_terms(Z[fit], y[fit], Z[held], y[held])
    rms = math.sqrt(float(np.mean(y[held] ** 2)))
    out = {"library_size": len(library), "heldout_rms": rms, "terms": [], "heldout_shrink": 0.0}
    if sp is None or not sp.keep:
        out["finds"] = (
            f"nothing: no term of the library ({len(library)} named terms) closes {MIN_TERM_SHRINK:.0%} of the "
            f"held-out residual ({rms:.3g} {unit} rms)"
        )
        return out
    for j, c in zip(sp.keep, sp.coef, strict=True):
        term, variable, cunit, _ = library[j]
        coef = float(c / scale[j])
        out["terms"].append({"term": term, "variable": variable, "coefficient": coef, "unit": cunit,
                             "text": f"{coef:.4g} {cunit}", "heldout_shrink": float(sp.shrink[j])})  # fmt: skip
    out["heldout_shrink"] = float(1.0 - sp.ms_after / sp.ms_before)
    out["finds"] = "; ".join(
        f"{t['text']} ({t['term']}, held-out shrink {t['heldout_shrink']:.2f})" for t in out["terms"]
    )
    return out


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


def diagnose_hsm150(folder, window_s: float = 3.0) -> dict:
    """Steady states (last ``window_s`` [s] before the step and before the end) of every
    ``idf_*.csv.gz`` run: Coulomb + viscous torque per direction from the measured (current)
    torque, inertia from the step time constant, run-to-run scatter, command vs measurement."""
    files = sorted(Path(folder).glob("idf_*.csv.gz"))
    if not files:
        raise DataError(f"{folder}: no idf_*.csv.gz runs")
    runs, raw = [], []
    for f in files:
        c = _read_table(f, (*HSM_COLUMNS, "pos_rad"))
        raw.append((f.name.removesuffix(".csv.gz"), c))
        t, w, cmd, meas = (c[k] for k in HSM_COLUMNS)
        k = int(np.flatnonzero(np.diff(cmd) != 0)[0]) + 1
        t_step = float(t[k])
        pre = (t >= t_step - window_s) & (t < t_step)
        post = t >= t[-1] - window_s
        w1, w2 = float(w[pre].mean()), float(w[post].mean())
        m1, m2 = float(meas[pre].mean()), float(meas[post].mean())
        _, _, T = _step_time_constant(t[k:] - t_step, w[k:])
        runs.append(
            {
                "run": f.name.removesuffix(".csv.gz"),
                "t_step_s": t_step,
                "torque_cmd_Nm": [float(cmd[pre].mean()), float(cmd[post].mean())],
                "torque_meas_Nm": [m1, m2],
                "speed_rad_per_s": [w1, w2],
                "speed_std_rad_per_s": [float(w[pre].std()), float(w[post].std())],
                "time_constant_s": T,
                "J_kgm2": (m2 - m1) * T / (w2 - w1),
                "J_from_cmd_kgm2": float(cmd[post].mean() - cmd[pre].mean()) * T / (w2 - w1),
            }
        )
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
    levels: dict = {}
    for r in runs:
        for i in (0, 1):
            lv = levels.setdefault(round(r["torque_cmd_Nm"][i], 4), {"speed": [], "meas": []})
            lv["speed"].append(r["speed_rad_per_s"][i])
            lv["meas"].append(r["torque_meas_Nm"][i])
    scatter = [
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
    J = np.array([r["J_kgm2"] for r in runs])
    Jc = np.array([r["J_from_cmd_kgm2"] for r in runs])
    return {
        "dataset": "HSM150 torque steps (malik-robert/HSM150-data)",
        "runs": runs,
        "friction_from_measured_torque": friction,
        "inertia": {
            "J_kgm2_mean": float(J.mean()),
            "J_kgm2_std": float(J.std(ddof=1)),
            "J_kgm2_range": [float(J.min()), float(J.max())],
            "J_from_cmd_kgm2_mean": float(Jc.mean()),
            "J_from_cmd_kgm2_std": float(Jc.std(ddof=1)),
            "basis": "J = dT_meas*T/dw with T the first-order time constant after the step; the same "
            "with the commanded torque step in J_from_cmd",
        },
        "scatter_by_command": scatter,
        "remainder": hsm150_remainder(raw, friction, float(J.mean())) if len(friction) == 2 else None,
        "reference_figures": {
            "J_catalog_kgm2": 1.2e-4,
            "B_catalog_Nms_per_rad": 7.03e-5,
            "J0_identified_kgm2": 1.2153e-4,
            "B0_identified_Nms_per_rad": 6.9498e-5,
            "source": "scalars in the MAT files / Parameters_HSM150.m (B0 is an incremental slope, no Coulomb)",
        },
        "cannot_say": [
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
        ],
    }


# ---------------------------------------------------------------------------------------------
# rack and pinion: one stroke with a load cell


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
    for lag in EMPS_LAGS_MS:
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


def diagnose_rack_pinion(folder, v_min_m_per_s: float = 0.05) -> dict:
    """Friction of the single stroke: load-cell force aligned to the servo speed (author's +4 ms
    shift, 2nd-order 30 Hz zero-phase low-pass), acceleration by differences, OLS of
    ``F = m*a + Fc + Fv*v`` over ``v > v_min_m_per_s`` with m free and with m = 24.7 kg."""
    folder = Path(folder)
    ni = _read_table(folder / "ni_force_si.csv", ("t_s", "force_N"), min_rows=200)
    mr = _read_table(folder / "mr_servo_si.csv", ("t_s", "v_m_per_s"), min_rows=200)
    t = mr["t_s"]
    force = np.interp(t, ni["t_s"] + RACK_SHIFT_S, ni["force_N"])
    dt = float(np.mean(np.diff(t)))
    b, a = signal.butter(2, 30.0 * 2.0 * dt)
    v = signal.filtfilt(b, a, mr["v_m_per_s"])
    force = signal.filtfilt(b, a, force)
    acc = np.gradient(v, dt)

    def fit(v_min, mass=None):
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

    free = fit(v_min_m_per_s)
    spread = [fit(x) for x in (0.02, 0.1)]
    remainder = rack_remainder(t, v, acc, force, free, v_min_m_per_s)
    moving = np.flatnonzero(v > 0.01)
    return {
        "dataset": "rack-and-pinion stroke (KonradMnich/friction-identification)",
        "mass_free": free,
        "mass_fixed": {**fit(v_min_m_per_s, RACK_MASS_KG), "m_kg": RACK_MASS_KG},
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
        "force_at_rest_after_N": float(force[t > t[moving[-1]] + 0.05].mean())
        if np.any(t > t[moving[-1]] + 0.05)
        else None,
        "reference_figures": {
            "m_kg": RACK_MASS_KG,
            "dry_N": 10.0,
            "viscous_Nspm": 67.44,
            "peak_N": 29.63,
            "v_stribeck_m_per_s": 0.01352,
            "model": "F = c1 + c2*v + v*(c3-c1)*e/c4*exp(-v/c4) (author's fit, coeffs_for_friction_model.mat)",
        },
        "note": "the standard deviations assume white residuals; the load-cell force oscillates by "
        "10..20 N, so they are optimistic: the threshold spread is the more honest uncertainty",
        "cannot_say": [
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
        ],
    }
