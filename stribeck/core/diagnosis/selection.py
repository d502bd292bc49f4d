"""Step 5 of the diagnosis, forward selection: the best significant candidate that does not
grow the common gap, else the best pair of u candidates fitted jointly; then a second effect on
what the first one leaves, the u candidates refitted along with it (:func:`select`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from itertools import combinations

import numpy as np

from stribeck.core.diagnosis.candidates import CANDIDATES, Fitted
from stribeck.core.diagnosis.data import Recording, replace_u
from stribeck.core.diagnosis.nominal import gap_ms
from stribeck.core.diagnosis.scoring import Baseline, NoiseFloor, Ranking, Scored, fit_candidates, score_candidate

TIE = 0.02
"""scores this close count as a tie (see _top)"""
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


def _top(scored: list) -> list:
    """The best significant, admitted candidate: the highest score; among those within TIE of
    it, the one that closes most of the common gap metric (candidates on one channel that
    explain it equally well, e.g. a string and a gear play, differ in how well they predict u)."""
    sig = [e for e in scored if e[1]["significant"] and admitted(e)]
    if not sig:
        return []
    best = sig[0][1]["score"]
    return [max((e for e in sig if e[1]["score"] >= best - TIE), key=lambda e: e[2])]


def _pair(rec: Recording, base: Baseline, ranking: Ranking, floor: NoiseFloor, device: str, lead: int = 3) -> list:
    """Joint fits of pairs among the ``lead`` best u-channel candidates (significant or not):
    each member refitted with the other's regressors; a pair counts when both members are
    significant given the other. Returns the best such pair's (fitted, score, shrink) or []."""
    us = [e[0] for e in ranking.scored if e[0].channel == "u" and e[0].extra.get("columns") is not None][:lead]
    best, best_ms = [], math.inf
    for a, b in combinations(us, 2):
        out = []
        for this, other in ((a, b), (b, a)):
            g = CANDIDATES[this.name](replace_u(rec, rec.u, known=other.extra["columns"]), base.nominal, device)
            sh = base.shrink(rec, g.u_hat)
            out.append((g, score_candidate(g, floor.by_candidate.get(this.name), ranking.n_eff, sh), sh))
        if all(sc["significant"] for _, sc, _ in out):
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
class _Second:
    """What a second effect is weighed on: the recording with the first effect known."""

    first: Fitted
    refitted: dict[str, Fitted]
    """the u candidates refitted along with the first effect"""
    joint: bool
    """the first effect's regressors join the refits (else its correction is taken as known)"""
    shift: np.ndarray
    """the first effect's correction of the nominal prediction [A]"""


def _second_data(rec: Recording, base: Baseline, cands: dict[str, Fitted], f1: Fitted, device: str) -> _Second:
    if f1.channel == "u" and f1.name != "dynamic_friction":
        rec2, joint = replace_u(rec, rec.u, known=f1.extra["columns"]), True
    else:  # the first effect's correction taken as known
        rec2, joint = replace_u(rec, rec.u - (f1.u_hat - base.u_nominal)), False
    u_names = {n for n, f in cands.items() if f.channel == "u" and n != f1.name}
    return _Second(f1, fit_candidates(rec2, base.nominal, device, only=u_names), joint, f1.u_hat - base.u_nominal)


def _beside(rec: Recording, base: Baseline, s: _Second, e: Scored, floor: NoiseFloor, n_eff: float) -> Scored:
    """A candidate with the first effect: a u candidate refitted with it, another channel's as
    it is (its own channel is untouched by the first effect), its u prediction corrected."""
    f, sc, _ = e
    g = s.refitted.get(f.name)
    if g is not None:
        f2u = g.u_hat if s.joint else g.u_hat + s.shift
        sh2 = 1.0 - gap_ms(rec, f2u) / base.gap_nominal
        return (replace(g, u_hat=f2u), score_candidate(g, floor.by_candidate.get(f.name), n_eff, sh2), sh2)
    f2u = f.u_hat + s.shift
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


def _second_effect(
    rec: Recording,
    base: Baseline,
    cands: dict[str, Fitted],
    ranking: Ranking,
    floor: NoiseFloor,
    f1: Fitted,
    device: str,
) -> tuple[Scored | None, list[dict]]:
    """The best second effect beside the one found, ``f1`` (or None), and every one weighed."""
    s = _second_data(rec, base, cands, f1, device)
    ms1 = gap_ms(rec, f1.u_hat)
    best2, tried = None, []
    for e in ranking.scored:
        f, sc, _ = e
        if f.name == s.first.name or (not sc["significant"] and f.name not in s.refitted):
            continue
        cand = _beside(rec, base, s, e, floor, ranking.n_eff)
        gain = ms1 - gap_ms(rec, cand[0].u_hat)
        # on the first one's channel a second effect must close more; elsewhere it must not
        # open the gap again (see SECOND_TOLERANCE)
        slack = 0.0 if f.channel == s.first.channel else SECOND_TOLERANCE * base.gap_nominal
        cand, entry = _weighed(f.name, cand, gain)
        tried.append(entry)
        if cand[1]["significant"] and gain > -slack and (best2 is None or cand[1]["score"] > best2[1]["score"]):
            best2 = cand
    return best2, tried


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
    rec: Recording, base: Baseline, cands: dict[str, Fitted], ranking: Ranking, floor: NoiseFloor, device: str
) -> Selection:
    """The first effect (or a pair), then a second one beside a single first effect."""
    found = _top(ranking.scored)
    if not found:  # two effects may each hide the other: try the leading u candidates in pairs
        found = _pair(rec, base, ranking, floor, device)
        if found and gap_ms(rec, found[-1][0].u_hat) > (1.0 + SECOND_TOLERANCE) * base.gap_nominal:
            found = []  # a pair that grows the common gap is not admitted either
    if len(found) != 1:
        return Selection(found)
    best2, tried = _second_effect(rec, base, cands, ranking, floor, found[0][0], device)
    return Selection([*found, best2] if best2 is not None else found, tried)
