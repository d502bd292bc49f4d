"""Steps 2 and 4 of the diagnosis: the nominal model re-identified (:func:`reidentify`), the
candidates fitted (:func:`fit_candidates`), the noise floor each leaves where nothing is
missing (:func:`noise_floor`) and their scores against it (:func:`rank`).

Scores. Each candidate is scored on its own channel (u, i, x or theta) by how much of the
*explainable* held-out mean square it removes, score = (MS_before - MS_after) / (MS_before -
MS_floor), where MS_floor is what the same candidate leaves on a null recording: the same
protocol re-simulated with the re-identified nominal model and the logger's noise (a
parametric bootstrap of "nothing is missing"). A candidate is significant when it removes
clearly more than it removes on the null recording and more than the noise floor's own
scatter; without a protocol the null is the recording with the candidate's correction
shifted in time (block surrogates).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from stribeck.core.diagnosis.candidates import CANDIDATES, Fitted
from stribeck.core.diagnosis.data import Recording, prepare
from stribeck.core.diagnosis.limits import Limits
from stribeck.core.diagnosis.nominal import DATASHEET, J_PRIME, NominalFit, correlation_samples, fit_nominal, gap_ms
from stribeck.core.trace import Trace

PAYLOAD_TOLERANCE = 0.10
"""a J' more than this far from the datasheet's is a payload (a fraction of it)"""
SIGNIFICANCE_FACTOR = 3.0
"""a significant candidate removes more than this many times what it removes on the null"""
MIN_SCORE = 0.5
"""... and at least half of the explainable gap on its channel"""
PARAM_PENALTY = 0.01
"""score penalty per fitted parameter, for choosing between candidates that explain as much"""

Scored = tuple[Fitted, dict, float]
"""a fitted candidate, its scores (:func:`score_candidate`) and its held-out shrink of the common
u gap metric (a fraction of it)"""


@dataclass(frozen=True, slots=True)
class Baseline:
    """The nominal model re-identified on the fitting part, and what it and the datasheet's
    model leave of the gap."""

    nominal: NominalFit
    u_datasheet: np.ndarray
    """the datasheet model's prediction of u [A]"""
    u_nominal: np.ndarray
    """the re-identified model's prediction of u [A]"""
    gap_datasheet: float
    """the gap metric of the datasheet's model [A^2]"""
    gap_nominal: float
    """... of the re-identified one [A^2]"""

    def shrink(self, rec: Recording, u_hat: np.ndarray) -> float:
        """The held-out shrink of the common gap metric by ``u_hat`` (a fraction of it)."""
        return 1.0 - gap_ms(rec, u_hat) / self.gap_nominal if self.gap_nominal > 0 else 0.0


def reidentify(rec: Recording) -> Baseline:
    """Step 2: the nominal model refitted on the fitting part."""
    nom = fit_nominal(rec, rec.fit)
    u_ds = DATASHEET.predict(rec.omega, rec.domega)
    u_nom = nom.predict(rec.omega, rec.domega)
    return Baseline(nom, u_ds, u_nom, gap_ms(rec, u_ds), gap_ms(rec, u_nom))


def fit_candidates(
    rec: Recording, nom: NominalFit, device: str, only=None, limits: Limits | None = None
) -> dict[str, Fitted]:
    """Every candidate (or those named in ``only``) that the recording's channels allow, fitted;
    one that cannot be fitted on it is left out, and said in ``limits``."""
    limits = Limits() if limits is None else limits
    out = {}
    for name, fn in CANDIDATES.items():
        if only is not None and name not in only:
            continue
        f = limits.attempt(f"candidate {name}", "left out of the diagnosis", lambda fn=fn: fn(rec, nom, device), None)
        if f is not None:
            out[name] = f
    return out


@dataclass(frozen=True, slots=True)
class NoiseFloor:
    """What the candidates remove where nothing is missing."""

    run: Trace | None
    """the recording's protocol re-simulated, noise-free, with the re-identified model (None
    without a protocol)"""
    null: Recording | None
    """``run`` with the logger's noise"""
    gap: float | None
    """the gap metric the null recording's own refit leaves [A^2]"""
    by_candidate: dict[str, tuple[float, float]] = field(default_factory=dict)
    """each candidate's (before, after) on the null recording, or on its time-shifted surrogate"""

    @property
    def kind(self) -> str:
        return "null recording" if self.null is not None else "time-shifted surrogates"


def _nominal_run(rec: Recording, nom: NominalFit) -> Trace | None:
    """The recording's protocol re-simulated, noise-free, with the re-identified nominal model."""
    if rec.protocol is None:
        return None
    from stribeck.core.diagnosis.closedloop import nominal_unit
    from stribeck.core.recording.record import record

    return record(rec.protocol, nominal_unit(nom), rate_hz=rec.rate_hz)


def _null_recording(rec: Recording, run: Trace, seed: int = 12345) -> Recording:
    """``run`` with the logger's noise: what the data would look like if nothing were missing."""
    from stribeck.core.recording.record import add_logger_noise
    from stribeck.core.standin import LoggerNoise

    cols = add_logger_noise(dict(run.signals), LoggerNoise(), seed)
    keep = {k: v for k, v in cols.items() if k in ("t", "u", "omega", "theta", "x", "i") and rec.has(k)}
    return prepare(Trace(keep, {"protocol": rec.protocol}))


def _surrogates(rec: Recording, base: Baseline, cands: dict[str, Fitted]) -> NoiseFloor:
    floors = {n: _surrogate_floor(rec, f, base.u_nominal) for n, f in cands.items() if f.channel == "u"}
    return NoiseFloor(None, None, None, floors)


def _surrogate_floor(rec: Recording, f: Fitted, nom_u: np.ndarray) -> tuple[float, float]:
    """Without a protocol: the candidate's u correction shifted by ~1/3 of the record."""
    shift = rec.n // 3
    corr = np.roll(f.u_hat - nom_u, shift)
    return gap_ms(rec, nom_u), gap_ms(rec, nom_u + corr)


def noise_floor(rec: Recording, base: Baseline, cands: dict[str, Fitted], device: str, limits: Limits) -> NoiseFloor:
    """The same candidates on a null recording of the protocol; without a protocol, or where the
    protocol cannot be re-simulated, the u candidates' corrections shifted in time."""
    run = None
    if rec.protocol is not None:
        run = limits.attempt("noise floor", "time-shifted surrogates instead of a null recording",
                             lambda: _nominal_run(rec, base.nominal), None)  # fmt: skip
    if run is None:
        return _surrogates(rec, base, cands)
    null = _null_recording(rec, run)
    nom0 = limits.attempt("noise floor", "time-shifted surrogates: the null recording cannot be re-identified",
                          lambda: fit_nominal(null, null.fit), None)  # fmt: skip
    if nom0 is None:
        return _surrogates(rec, base, cands)
    gap0 = gap_ms(null, nom0.predict(null.omega, null.domega))
    fitted = fit_candidates(null, nom0, device, set(cands), limits)
    return NoiseFloor(run, null, gap0, {n: (f.channel_before, f.channel_after) for n, f in fitted.items()})


def score_candidate(f: Fitted, floor: tuple[float, float] | None, n_eff: float, shrink: float) -> dict:
    """Channel score, significance and the ranking score of a fitted candidate (``shrink``,
    its held-out shrink of the common u metric, is reported beside it, not mixed in).

    ``floor``: (before, after) of the same candidate on the null recording; what noise leaves
    on that channel is the smaller of the two. Significant: the candidate removes at least
    half of the explainable mean square, more than SIGNIFICANCE_FACTOR times what it removes
    on the null, and more than 4 standard errors of the floor's own estimate (n_eff
    independent held-out samples)."""
    before, after = f.channel_before, f.channel_after
    d = before - after
    if floor is not None:
        nb, na = floor
        d_null = max(nb - na, 0.0)
        floor_ms = min(nb, na, before)
    else:
        d_null, floor_ms = 0.0, 0.0
    explainable = max(before - floor_ms, 0.05 * before, 1e-300)
    score = float(np.clip(d / explainable, -1.0, 1.2))
    se = floor_ms * math.sqrt(2.0 / max(n_eff, 1.0))
    significant = bool(before > 0 and score >= MIN_SCORE and d > SIGNIFICANCE_FACTOR * d_null and d > 4.0 * se)
    if f.name == "payload":
        ratio = f.params["J_prime_A_per_rps2"] / J_PRIME
        significant = significant and abs(ratio - 1.0) > PAYLOAD_TOLERANCE
    return {
        "score": float(score - PARAM_PENALTY * f.n_params),
        "channel_score": score,
        "significant": significant,
        "channel": f.channel,
        "channel_before": float(before),
        "channel_after": float(after),
        "null_floor": None if floor is None else float(floor_ms),
    }


@dataclass(frozen=True, slots=True)
class Ranking:
    """The candidates scored: significant ones first, then by score."""

    scored: list[Scored]
    n_eff: float
    """independent held-out samples of the nominal residual"""


def rank(rec: Recording, base: Baseline, cands: dict[str, Fitted], floor: NoiseFloor) -> Ranking:
    """Each candidate's scores against its noise floor, and the candidates in their ranking."""
    n_eff = float(np.sum(rec.moving & ~rec.fit)) / correlation_samples(rec.u - base.u_nominal)
    scored = []
    for name, f in cands.items():
        shrink = base.shrink(rec, f.u_hat)
        scored.append((f, score_candidate(f, floor.by_candidate.get(name), n_eff, shrink), shrink))
    scored.sort(key=lambda e: (e[1]["significant"], e[1]["score"]), reverse=True)
    return Ranking(scored, n_eff)
