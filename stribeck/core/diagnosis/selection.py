"""Step 5 of the diagnosis, forward selection (:func:`select`): the significant candidate that
closes most of the common gap, else the best pair of u candidates fitted jointly; then, one at a
time, the next effect on what the found ones leave, the u candidates refitted jointly with the
found effects' regressors, until none is significant or none closes more of the gap."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from itertools import combinations

import numpy as np

from stribeck.core.diagnosis.candidates import CANDIDATES, Fitted
from stribeck.core.diagnosis.candidates.base import u_hat_on
from stribeck.core.diagnosis.candidates.channel_i import joint_params
from stribeck.core.diagnosis.data import Recording, replace_u
from stribeck.core.diagnosis.limits import Limits
from stribeck.core.diagnosis.nominal import gap_ms
from stribeck.core.diagnosis.scoring import Baseline, NoiseFloor, Ranking, Scored, fit_candidates, score_candidate

TIE = 0.02
"""shrinks of the common gap this close (a fraction of it) are a tie (see _by_gain)"""
SECOND_TOLERANCE = 0.01
"""a second effect on another channel than the first, significant there, may leave the common
metric up to this fraction of the gap before worse than the first effect alone: its evidence
can lie in what the first one's u model already carries (a string's stretch carries the
friction, so a direction asymmetry beside it shows in the Coulomb offset, not in the current
residual)"""
DRIFT_SECOND_FLOORS = 4.0
"""a thermal drift beside a first effect is found when, refitted with it, it removes this many
null floors of its channel and its viscous friction falls (a drift from a cold start): the half
of the explainable mean square (MIN_SCORE) cannot be asked of it there, as what the first
effect's model misses counts as explainable and no model re-simulated holds that (see the
diagnosis page's "A drift beside another effect"). Set on the seeds that page names, then
checked on fresh ones."""


def admitted(e) -> bool:
    """A candidate may be found only if it does not grow the common held-out gap by more than
    SECOND_TOLERANCE of it (its shrink >= -SECOND_TOLERANCE)."""
    return e[2] >= -SECOND_TOLERANCE


def _by_gain(scored: list, gain) -> Scored:
    """The candidate that closes most of the common gap (``gain``); those within TIE of it are a
    tie the common metric cannot break, and their own channels' scores do (a gear play and
    bristles, or a lag and a delay, close about as much of u)."""
    top = max(gain(e) for e in scored)
    return max((e for e in scored if gain(e) >= top - TIE), key=lambda e: e[1]["score"])


def _top(scored: list) -> list:
    """The first effect: of the significant, admitted candidates, the one that closes most of
    the common gap metric, not the best on its own channel (which would rank a lag read on i
    above a cogging that closes four times as much of u)."""
    sig = [e for e in scored if e[1]["significant"] and admitted(e)]
    return [_by_gain(sig, lambda e: e[2])] if sig else []


def _pair(
    rec: Recording, base: Baseline, ranking: Ranking, floor: NoiseFloor, device: str, limits: Limits, lead: int = 3
) -> list:
    """Joint fits of pairs among the ``lead`` best u-channel candidates (significant or not):
    each member refitted with the other's regressors; a pair counts when both members are
    significant given the other. Returns the best such pair's (fitted, score, shrink) or []."""
    us = [e[0] for e in ranking.scored if e[0].channel == "u" and e[0].extra.get("columns") is not None][:lead]
    best, best_ms = [], math.inf
    for a, b in combinations(us, 2):
        out = []
        for this, other in ((a, b), (b, a)):
            rec2 = replace_u(rec, rec.u, known=other.extra["columns"])
            fit = CANDIDATES[this.name]
            step = f"candidate {this.name} beside {other.name}"
            g = limits.attempt(
                step, "the pair is not tried", lambda fit=fit, r=rec2: fit(r, base.nominal, device), None
            )
            if g is None:
                break
            sh = base.shrink(rec, g.u_hat)
            out.append((g, score_candidate(g, floor.by_candidate.get(this.name), ranking.n_eff, sh), sh))
        if len(out) == 2 and all(sc["significant"] for _, sc, _ in out):
            joint = min(gap_ms(rec, g.u_hat) for g, _, _ in out)
            if joint < best_ms:
                best, best_ms = sorted(out, key=lambda e: e[1]["score"], reverse=True), joint
    return best


def _drift_beside(f: Fitted, floors_closed: float | None) -> bool:
    """A drift refitted beside a first effect: it removes more than DRIFT_SECOND_FLOORS null
    floors of its channel and its viscous friction falls."""
    falls = (f.params.get("fall_per_min") or 0.0) > 0.0
    return bool(falls and floors_closed is not None and floors_closed > DRIFT_SECOND_FLOORS)


@dataclass(frozen=True, slots=True)
class _Beside:
    """What the next effect is weighed on: the recording with the effects found so far known."""

    refitted: dict[str, Fitted]
    """the u candidates refitted along with the found effects' u regressors"""
    known: np.ndarray | None
    """those regressors (N x q)"""
    shift: np.ndarray
    """the found effects' corrections that are not refitted jointly (another channel's, or the
    bristles', which replace the base columns) [A]"""
    u_after: np.ndarray
    """the prediction of u with every effect found so far [A]"""
    found_i: list[Fitted]
    """the found amplifier effects (lag, delay), in order"""


def _joint(f: Fitted) -> bool:
    """A found effect whose u regressors join the next refits (else its correction is taken as known)."""
    return f.channel == "u" and f.name != "dynamic_friction" and f.extra.get("columns") is not None


def _correction(f: Fitted, u_before: np.ndarray, found_i: list[Fitted]) -> np.ndarray:
    """What a found effect that is not refitted jointly adds to the prediction of u [A]: an
    amplifier's u - A(u) (a lag or delay between command and current; beside another one found,
    the joint lag-and-delay model's, less what the found one adds), else what it changed of the
    prediction (``u_before``, the prediction without it)."""
    if f.channel != "i" or f.extra.get("correction") is None:
        return f.u_hat - u_before
    if not found_i:
        return f.extra["correction"]
    return f.extra["joint_correction"] - sum(_correction(g, u_before, found_i[:k]) for k, g in enumerate(found_i))


def _beside_data(
    rec: Recording, base: Baseline, cands: dict[str, Fitted], found: list[Scored], device: str, limits: Limits
) -> _Beside:
    shift, u_prev, found_i = np.zeros(rec.n), base.u_nominal, []
    for f, _, _ in found:
        if not _joint(f):
            shift = shift + _correction(f, u_prev, found_i)
        found_i += [f] if f.channel == "i" else []
        u_prev = f.u_hat
    cols = [f.extra["columns"] for f, _, _ in found if _joint(f)]
    known = np.column_stack(cols) if cols else None
    rec2 = replace_u(rec, rec.u - shift, known=known)
    names = {f.name for f, _, _ in found}
    u_names = {n for n, f in cands.items() if f.channel == "u" and n not in names}
    refitted = fit_candidates(rec2, base.nominal, device, u_names, limits)
    return _Beside(refitted, known, shift, found[-1][0].u_hat, found_i)


def _beside(
    rec: Recording, base: Baseline, s: _Beside, e: Scored, floor: NoiseFloor, n_eff: float, device: str
) -> Scored:
    """A candidate with the found effects: a u candidate refitted with them, another channel's as
    it is (its own channel is untouched by them), its correction added to the prediction of u."""
    f, sc, _ = e
    g = s.refitted.get(f.name)
    if g is not None:
        f2u = g.u_hat + s.shift
        sh2 = 1.0 - gap_ms(rec, f2u) / base.gap_nominal
        return (replace(g, u_hat=f2u), score_candidate(g, floor.by_candidate.get(f.name), n_eff, sh2), sh2)
    if f.channel == "i" and f.extra.get("correction") is not None:
        c = _correction(f, s.u_after, s.found_i)  # the found effects refitted on what the amplifier passes
        f2u = u_hat_on(replace_u(rec, rec.u, known=s.known), base.nominal, rec.u - s.shift - c, device)
    else:
        f2u = s.u_after + (f.u_hat - base.u_nominal)
    sh2 = 1.0 - gap_ms(rec, f2u) / base.gap_nominal
    return (replace(f, u_hat=f2u), sc, sh2)


def _weighed(name: str, cand: Scored, gain: float) -> tuple[Scored, dict]:
    """The second candidate as the JSON lists it; a drift found by DRIFT_SECOND_FLOORS marked so."""
    c2 = cand[1]
    closed = c2["channel_before"] - c2["channel_after"]
    floors_closed = closed / c2["null_floor"] if c2.get("null_floor") else None
    entry = {"name": name, "score": c2["score"], "channel_score": c2["channel_score"],
             "null_floors_closed": floors_closed, "significant": c2["significant"],
             "gain_A2": float(gain), "heldout_shrink": float(cand[2]), "params": cand[0].params}  # fmt: skip
    if name == "thermal_drift" and not c2["significant"] and _drift_beside(cand[0], floors_closed):
        cand = (cand[0], {**c2, "significant": True, "by": "DRIFT_SECOND_FLOORS"}, cand[2])
        entry.update(significant=True, by="DRIFT_SECOND_FLOORS")
    return cand, entry


def _next_effect(
    rec: Recording,
    base: Baseline,
    cands: dict[str, Fitted],
    ranking: Ranking,
    floor: NoiseFloor,
    found: list[Scored],
    device: str,
    limits: Limits,
) -> tuple[Scored | None, list[dict]]:
    """The next effect beside those found (or None): of the significant ones that do not open
    the gap again, the one that closes most of what is left; and every one weighed."""
    s = _beside_data(rec, base, cands, found, device, limits)
    ms_now = gap_ms(rec, s.u_after)
    names = {f.name for f, _, _ in found}
    channels = {f.channel for f, _, _ in found}
    tol = SECOND_TOLERANCE * base.gap_nominal
    eligible, tried = [], []
    for e in ranking.scored:
        f, sc, _ = e
        if f.name in names or (not sc["significant"] and f.name not in s.refitted):
            continue
        cand = _beside(rec, base, s, e, floor, ranking.n_eff, device)
        gain = ms_now - gap_ms(rec, cand[0].u_hat)
        # on a found one's channel a next effect must close more; elsewhere it must not open
        # the gap again (see SECOND_TOLERANCE)
        slack = 0.0 if f.channel in channels else tol
        cand, entry = _weighed(f.name, cand, gain)
        tried.append({**entry, "step": len(found) + 1})
        if cand[1]["significant"] and gain > -slack:
            eligible.append(cand)
    if not eligible:
        return None, tried
    return _by_gain(eligible, lambda e: e[2]), tried


@dataclass(frozen=True, slots=True)
class Selection:
    """The effects found, each with its scores, in the order they were found."""

    found: list[Scored]
    second_tried: list[dict] = field(default_factory=list)
    """the second effects weighed beside the first one (the JSON's ``second_effect_candidates``)"""

    @property
    def fitted(self) -> list[Fitted]:
        return [f for f, _, _ in self.found]

    @property
    def names(self) -> list[str]:
        return [f.name for f, _, _ in self.found]

    def u_after(self, base: Baseline) -> np.ndarray:
        """The prediction of u with the found effects [A]: the last one found carries the ones before."""
        return self.found[-1][0].u_hat if self.found else base.u_nominal


def select(
    rec: Recording,
    base: Baseline,
    cands: dict[str, Fitted],
    ranking: Ranking,
    floor: NoiseFloor,
    device: str,
    limits: Limits,
) -> Selection:
    """The first effect (or a pair), then forward selection: the next effect beside those found,
    refitted jointly with them, until none is significant or none closes more of the gap."""
    found = _top(ranking.scored)
    if not found:  # two effects may each hide the other: try the leading u candidates in pairs
        found = _pair(rec, base, ranking, floor, device, limits)
        if found and gap_ms(rec, found[-1][0].u_hat) > (1.0 + SECOND_TOLERANCE) * base.gap_nominal:
            found = []  # a pair that grows the common gap is not admitted either
    tried: list[dict] = []
    while found and len(found) < len(cands):
        nxt, weighed = _next_effect(rec, base, cands, ranking, floor, found, device, limits)
        tried += weighed
        if nxt is None:
            break
        found.append(nxt)
    return Selection(_amplifier_pair(found), tried)


def _amplifier_pair(found: list[Scored]) -> list[Scored]:
    """A lag and a delay found together carry the joint amplifier model's parameters."""
    names = [f.name for f, _, _ in found]
    if not {"current_lag", "time_delay"} <= set(names):
        return found
    joint = joint_params(found[names.index("current_lag")][0])
    return [(replace(f, params=joint[f.name]), sc, sh) if f.name in joint else (f, sc, sh) for f, sc, sh in found]
