"""What no catalogue effect explains: the residual left after the found effects, fitted on the
fitting part against a library of named physical terms by orthogonal matching pursuit
(scikit-learn), the number of terms chosen on the held-out part.

Every term is a column in equivalent current: its coefficient is in A per unit of its
variable (``unit``), and a term says which variable it reads (position, speed, angle, time,
current, acceleration, direction) so that the remainder can name it. Columns and residual are
low-passed as the gap metric takes them (a linear filter: fitting the filtered columns is the
metric's own least squares), and the score is the gap metric's held-out shrink.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from stribeck.core.diagnosis.data import Recording, metric_residual, ms
from stribeck.core.params import NOMINAL_RIG

GEAR_RATIO = NOMINAL_RIG.gear_ratio
MAX_TERMS = 6
"""the most terms a remainder may hold"""
KEEP_WITHIN = 0.02
"""the sparsest path point whose held-out gap is within this fraction of the residual's gap of
the best one is kept (fewer terms when more buy almost nothing)"""
MIN_TERM_SHRINK = 0.03
"""a kept term must close at least this share of the residual's held-out gap as it enters"""
DRUM_ORDERS = tuple(range(1, 13))
"""drum-angle harmonics in the library [per drum rev]; 6 and 12 are the motor's 1 and 2"""
LAGS_MS = (2.0, 5.0)
"""lags of the current command and of the acceleration in the library [ms]"""


@dataclass(frozen=True)
class Term:
    name: str
    variable: str
    unit: str
    """the coefficient's unit, as a phrase: '{coef} A per m of travel, both directions'"""
    group: str
    """sin and cos of one harmonic share a group and are reported as one amplitude"""


def lagged(v: np.ndarray, n: int) -> np.ndarray:
    """``v`` delayed by ``n`` samples, its first value held before its start."""
    out = np.empty_like(v)
    out[:n] = v[0]
    out[n:] = v[:-n]
    return out


def library(rec: Recording) -> tuple[list[Term], np.ndarray]:
    """The named terms and their columns (N x p) on the recording."""
    w, s = rec.omega, np.sign(rec.omega)
    tt = rec.t - rec.t[0]
    terms: list[tuple[Term, np.ndarray]] = []

    def add(name, variable, unit, col, group=None):
        terms.append((Term(name, variable, unit, group or name), col))

    add("constant", "direction", "A, both directions", np.ones_like(w))
    add("sign(omega)", "direction", "A against the motion", s)
    add("omega", "speed", "A per rps", w)
    add("omega*|omega|", "speed", "A per rps^2 (a drag growing with the square of the speed)", w * np.abs(w))
    add("omega^3", "speed", "A per rps^3", w**3)
    add("sign(omega)*sqrt|omega|", "speed", "A per sqrt(rps), against the motion", s * np.sqrt(np.abs(w)))
    add("sign(omega)*exp(-|omega|)", "speed", "A at low speed (falling over 1 rps), against the motion",
        s * np.exp(-np.abs(w)))  # fmt: skip
    x = rec.position_m
    if x is not None:
        xc = x - float(np.mean(x))
        add("x", "position", "A per m of travel, both directions", xc)
        add("x^2", "position", "A per m^2 of travel, both directions", xc**2)
        add("sign(omega)*x", "position", "A per m of travel, against the motion", s * xc)
        add("omega*x", "position", "A per (rps m)", w * xc)
    if rec.theta is not None:
        for k in DRUM_ORDERS:
            ph = 2.0 * math.pi * k * rec.theta / GEAR_RATIO
            g = f"drum{k}"
            what = f"A at {k} per drum revolution" + (f" ({k // 6} per motor revolution)" if k % 6 == 0 else "")
            add(f"sin(2pi*{k}*theta_drum)", "angle", what, np.sin(ph), g)
            add(f"cos(2pi*{k}*theta_drum)", "angle", what, np.cos(ph), g)
    add("t", "time", "A per minute, both directions", tt / 60.0)
    add("omega*t", "time", "A per rps per minute (viscous drift)", w * tt / 60.0)
    add("exp(-t/30 s)", "time", "A decaying over 30 s", np.exp(-tt / 30.0))
    add("omega*exp(-t/30 s)", "time", "A per rps decaying over 30 s", w * np.exp(-tt / 30.0))
    add("domega/dt", "acceleration", "A per rps/s (an inertia error)", rec.domega)
    for lag in LAGS_MS:
        n = max(1, round(lag * 1e-3 * rec.rate_hz))
        add(f"u(t-{lag:g} ms)-u(t)", "current", f"A per A of command change over {lag:g} ms", lagged(rec.u, n) - rec.u)
        add(f"domega/dt(t-{lag:g} ms)", "acceleration", f"A per rps/s, {lag:g} ms late", lagged(rec.domega, n))
    names = [t for t, _ in terms]
    return names, np.column_stack([c for _, c in terms])


def _describe(term: Term, coef: float, amp: float | None) -> str:
    if term.group.startswith("drum"):
        return f"{amp:.3g} {term.unit}"
    return f"{coef:.3g} {term.unit}"


@dataclass(frozen=True)
class Sparse:
    """A sparse set of library columns (:func:`sparse_terms`)."""

    keep: list[int]
    """the kept columns, in the order they entered"""
    coef: np.ndarray
    """their coefficients, refitted together on the fitting part (on the scaled columns)"""
    shrink: dict[int, float]
    """each kept column's held-out shrink as it entered"""
    ms_before: float
    """the held-out mean square of the residual alone"""
    ms_after: float
    """... and with the kept columns"""


def sparse_terms(Zf: np.ndarray, yf: np.ndarray, Zh: np.ndarray, yh: np.ndarray) -> Sparse | None:
    """Orthogonal matching pursuit (scikit-learn) of ``yf`` on the columns ``Zf`` (fitting part,
    scaled), scored on ``Zh``, ``yh`` (held out): the sparsest path point within KEEP_WITHIN of the
    best held-out mean square, then only the columns that close MIN_TERM_SHRINK as they enter.
    None when too few samples or nothing to explain."""
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.linear_model import OrthogonalMatchingPursuit

    ms0 = ms(yh)
    if ms0 <= 0 or len(yf) < 10 or len(yh) < 10:
        return None
    path = []
    order: list[int] = []
    for k in range(1, MAX_TERMS + 1):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", (ConvergenceWarning, RuntimeWarning, UserWarning))
            c = OrthogonalMatchingPursuit(n_nonzero_coefs=k, fit_intercept=False).fit(Zf, yf).coef_
        for j in np.flatnonzero(c):
            if j not in order:
                order.append(int(j))
        path.append((k, c.copy(), ms(yh - Zh @ c)))
    best = min(p[2] for p in path)
    k_keep, coef, _ = next(p for p in path if p[2] <= best + KEEP_WITHIN * ms0)
    # in OMP's order, a term is kept when it closes MIN_TERM_SHRINK of the held-out gap beside
    # the terms kept before it (so each shrink is what it adds to the set reported)
    chosen = [j for j in order if coef[j] != 0.0][:k_keep]
    keep: list[int] = []
    shrink_of, prev = {}, ms0
    for j in chosen:
        sub = [*keep, j]
        c_sub, *_ = np.linalg.lstsq(Zf[:, sub], yf, rcond=None)
        now = ms(yh - Zh[:, sub] @ c_sub)
        if (prev - now) / ms0 >= MIN_TERM_SHRINK:
            keep.append(j)
            shrink_of[j], prev = (prev - now) / ms0, now
    if not keep:
        return Sparse([], np.zeros(0), {}, ms0, ms0)
    c_keep, *_ = np.linalg.lstsq(Zf[:, keep], yf, rcond=None)
    return Sparse(keep, c_keep, shrink_of, ms0, prev)


def scaled(X: np.ndarray, fit: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(columns scaled to unit RMS over ``fit``, the scales); an empty column stays zero."""
    scale = np.sqrt(np.mean(X[fit] ** 2, axis=0))
    ok = scale > 1e-12
    return np.where(ok, X / np.where(ok, scale, 1.0), 0.0), scale


def fit_remainder(rec: Recording, r: np.ndarray) -> dict:
    """The remainder of the current residual ``r`` [A]: the sparse set of library terms that
    closes most of its held-out gap, each with its coefficient and its held-out shrink."""
    terms, X = library(rec)
    fit, held = rec.moving & rec.fit, rec.moving & ~rec.fit
    y = metric_residual(rec, r)
    Xf = np.column_stack([metric_residual(rec, X[:, j]) for j in range(X.shape[1])])
    Z, scale = scaled(Xf, fit)
    out = {"terms": [], "heldout_shrink": 0.0, "variable": None, "library_size": len(terms)}
    sp = sparse_terms(Z[fit], y[fit], Z[held], y[held])
    if sp is None or not sp.keep:
        return out
    keep, c_keep, shrink_of, ms0, ms_keep = sp.keep, sp.coef, sp.shrink, sp.ms_before, sp.ms_after
    coef_units = {j: float(c / scale[j]) for j, c in zip(keep, c_keep, strict=True)}
    groups: dict[str, dict] = {}
    for j in keep:
        t = terms[j]
        g = groups.setdefault(t.group, {"name": t.name, "variable": t.variable, "columns": [], "shrink": 0.0})
        g["columns"].append(j)
        g["shrink"] += shrink_of[j]
    for gname, g in groups.items():
        t = terms[g["columns"][0]]
        cs = [coef_units[j] for j in g["columns"]]
        amp = float(math.hypot(*cs)) if gname.startswith("drum") else None
        if gname.startswith("drum"):
            g["name"] = f"ripple at {gname[4:]} per drum rev"
        out["terms"].append({
            "term": g["name"],
            "variable": g["variable"],
            "coefficient_A": cs[0] if amp is None else amp,
            "unit": t.unit,
            "text": _describe(t, cs[0], amp),
            "heldout_shrink": float(g["shrink"]),
        })  # fmt: skip
    out["terms"].sort(key=lambda e: e["heldout_shrink"], reverse=True)
    out["heldout_shrink"] = float(1.0 - ms_keep / ms0)
    out["variable"] = out["terms"][0]["variable"]
    out["u_correction"] = Z[:, keep] @ c_keep  # low-passed correction [A], for the caller
    return out


def describe(rem: dict, n: int = 3) -> str:
    """'0.41 A per m of travel, both directions (x, shrink 0.93); ...'"""
    if not rem["terms"]:
        return "nothing the library of named terms explains"
    return "; ".join(f"{t['text']} ({t['term']}, held-out shrink {t['heldout_shrink']:.2f})" for t in rem["terms"][:n])
