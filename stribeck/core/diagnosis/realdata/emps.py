"""The EMPS benchmark diagnosed: the reference model's candidate extra effects, fitted on the
estimation run only and scored on a second run, and the remainder of the best one in named
physical terms. The data's layout is described in ``shared/data/real/emps/README.md``; the
run, its regressor and the linear fits are in :mod:`.emps_model`."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from stribeck.core.diagnosis.realdata.emps_model import (
    REF_NAMES,
    EmpsRegressors,
    LinearFit,
    ReferenceFit,
    emps_regressors,
    fit_emps_reference,
    force_error,
    load_emps,
    ols,
    ref_columns,
    regressors,
)
from stribeck.core.diagnosis.realdata.table import LAGS_MS
from stribeck.core.diagnosis.remainder import lagged, scaled, sparse_terms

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
# candidate extra effects: (name, parameter names, columns(signals, **hyper), hyper grid)


def _asym_columns(s):
    dq = s["dq_m_per_s"]
    pos, neg = np.maximum(dq, 0.0), np.minimum(dq, 0.0)
    return [s["ddq_m_per_s2"], pos, np.sign(pos), neg, np.sign(neg)]


def _stribeck_columns(s, vs_m_per_s):
    dq = s["dq_m_per_s"]
    return [*ref_columns(s), np.sign(dq) * np.exp(-((dq / vs_m_per_s) ** 2))]


def _position_columns(s, q0_m, stroke_m, harmonics):
    sg = np.sign(s["dq_m_per_s"])
    cols = ref_columns(s)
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
    return [*ref_columns(s), _dahl_state(s["q_m"], x0_m)]


def _tanh_columns(s, v0_m_per_s):
    dq = s["dq_m_per_s"]
    return [s["ddq_m_per_s2"], dq, np.tanh(dq / v0_m_per_s), np.ones_like(dq)]


def _drift_columns(s):
    dq, t = s["dq_m_per_s"], s["t_s"]
    return [*ref_columns(s), t * dq, t * np.sign(dq)]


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
    reg = regressors(est)
    out = []
    for name, names, cols, grid, text in _candidates(reg):
        fits = [ols(name, names, (lambda s, c=cols, h=h: c(s, **h)), reg, h) for h in grid]
        out.append((min(fits, key=lambda f: f.relative_error), text))
    return out


# ---------------------------------------------------------------------------------------------
# the remainder: what the found effect leaves, in named physical terms

REMAINDER_SPLIT = 0.7
"""the remainder's terms are chosen on this first part of the estimation run, their number on
the rest of it; the held-out run only scores them"""
LOW_SPEED_M_PER_S = 0.02
"""the speed over which the low-speed friction term falls [m/s]"""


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
    for lag in LAGS_MS:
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
    reg = regressors(est)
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

    fit = ols(f"{base.name} + remainder", (*base.param_names, *names), columns, reg)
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
            part = ols("part", (*base.param_names, *names[:m]), lambda s, m=m: columns(s)[: len(base.theta) + m], reg)
            entry["heldout_force_error_with_it"] = force_error(part, val)
    return out


def _floats(d: dict) -> dict:
    return {k: (float(v) if isinstance(v, int | float | np.floating) else v) for k, v in d.items()}


def _effect_entry(fit: LinearFit, text: str, ref: ReferenceFit, val, before: float | None) -> dict:
    """One candidate's JSON: its parameters, its estimation and (with ``val``) held-out scores."""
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
    return entry


def _nominal(ref: ReferenceFit, est: EmpsRegressors) -> dict:
    """The reference fit's JSON."""
    names = ("M_kg", "Fv_Nspm", "Fc_N", "offset_N", "M_kg_std", "Fv_Nspm_std", "Fc_N_std", "offset_N_std",
             "relative_error", "error_std_N", "condition_number")  # fmt: skip
    return {**{n: getattr(ref, n) for n in names}, "n_samples": int(est.force_N.size), "procedure": ref.procedure}


def _validation(val: EmpsRegressors, before: float, top: dict | None) -> dict:
    refit = fit_emps_reference(val)
    return {
        "force_error_before": before,
        "force_error_after": top["heldout_force_error"] if top else before,
        "top_effect": top["name"] if top else None,
        "reference_refit_on_validation": {
            n: float(getattr(refit, n)) for n in (*REF_NAMES, "relative_error", "condition_number")
        },
        "note": "parameters are fitted on the estimation run only; the held-out run only ranks the "
        "candidates; the refit on the validation run is shown for comparison and used for nothing",
    }


def diagnose_emps(est_path, validate_path=None) -> dict:
    """Reference fit, candidate effects and (with ``validate_path``) their scores on a held-out
    run, as a JSON-serialisable dict; relative errors are fractions."""
    est = emps_regressors(load_emps(est_path))
    ref = fit_emps_reference(est)
    val = emps_regressors(load_emps(validate_path)) if validate_path is not None else None
    before = force_error(ref, val) if val is not None else None
    fitted = fit_emps_effects(est)
    fits = {fit.name: fit for fit, _ in fitted}
    effects = sorted((_effect_entry(fit, text, ref, val, before) for fit, text in fitted),
                     key=lambda e: e["score"], reverse=True)  # fmt: skip
    top = effects[0] if effects and effects[0]["score"] > 0 else None
    out = {
        "dataset": "EMPS (Janot, Gautier, Brunot 2019)",
        "nominal": _nominal(ref, est),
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
        out["validation"] = _validation(val, before, top)
    return out
