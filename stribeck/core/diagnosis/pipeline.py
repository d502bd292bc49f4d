"""``stribeck diagnose``: where the simulation departs from a recording, which unmodelled
effect causes it, and how much of the gap closes once it is added.

Pipeline of pure steps (each in its module, each testable alone): prepare the recording
(:mod:`.data`), re-identify the nominal model (:mod:`.nominal`), locate the gap
(:mod:`.locate`), fit and score the candidates (:mod:`.candidates`) against a noise floor
measured on a null recording, look for a second effect on what is left, and check the
closed loop (:mod:`.closedloop`).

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
import time
from dataclasses import replace

import numpy as np

from stribeck.core.diagnosis import locate
from stribeck.core.diagnosis.candidates import CANDIDATES, Fitted
from stribeck.core.diagnosis.data import METRIC_LOWPASS_HZ, Recording, metric_residual, ms, prepare, replace_u
from stribeck.core.diagnosis.nominal import DATASHEET, J_PRIME, NominalFit, correlation_samples, fit_nominal, gap_ms
from stribeck.core.trace import Trace

PAYLOAD_TOLERANCE = 0.10
"""a J' more than this far from the datasheet's is a payload (the issue's rule)"""
SIGNIFICANCE_FACTOR = 3.0
"""a significant candidate removes more than this many times what it removes on the null"""
MIN_SCORE = 0.5
"""... and at least half of the explainable gap on its channel"""
PARAM_PENALTY = 0.01
"""score penalty per fitted parameter, for choosing between candidates that explain as much"""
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
README's "A drift beside another effect"). Set on the seeds the README names, then checked on
fresh ones."""
HORIZON_S = 0.02
"""the short-horizon velocity prediction [s]"""


def _candidates(rec: Recording, nom: NominalFit, device: str, only=None) -> dict[str, Fitted]:
    out = {}
    for name, fn in CANDIDATES.items():
        if only is not None and name not in only:
            continue
        f = fn(rec, nom, device)
        if f is not None:
            out[name] = f
    return out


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


def _surrogate_floor(rec: Recording, f: Fitted, nom_u: np.ndarray) -> tuple[float, float]:
    """Without a protocol: the candidate's u correction shifted by ~1/3 of the record."""
    shift = rec.n // 3
    corr = np.roll(f.u_hat - nom_u, shift)
    return gap_ms(rec, nom_u), gap_ms(rec, nom_u + corr)


def _score(f: Fitted, floor: tuple[float, float] | None, n_eff: float, shrink: float) -> dict:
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


def _pair(rec, nom, scored, floors, n_eff, ms_nom, device, lead: int = 3) -> list:
    """Joint fits of pairs among the ``lead`` best u-channel candidates (significant or not):
    each member refitted with the other's regressors; a pair counts when both members are
    significant given the other. Returns the best such pair's (fitted, score, shrink) or []."""
    from itertools import combinations

    us = [e[0] for e in scored if e[0].channel == "u" and e[0].extra.get("columns") is not None][:lead]
    best, best_ms = [], math.inf
    for a, b in combinations(us, 2):
        out = []
        for this, other in ((a, b), (b, a)):
            g = CANDIDATES[this.name](replace_u(rec, rec.u, known=other.extra["columns"]), nom, device)
            sh = 1.0 - gap_ms(rec, g.u_hat) / ms_nom if ms_nom > 0 else 0.0
            out.append((g, _score(g, floors.get(this.name), n_eff, sh), sh))
        if all(sc["significant"] for _, sc, _ in out):
            joint = min(gap_ms(rec, g.u_hat) for g, _, _ in out)
            if joint < best_ms:
                best, best_ms = sorted(out, key=lambda e: e[1]["score"], reverse=True), joint
    return best


def _admitted(e) -> bool:
    """A candidate may be found only if it does not grow the common held-out gap by more than
    SECOND_TOLERANCE of it (its shrink >= -SECOND_TOLERANCE)."""
    return e[2] >= -SECOND_TOLERANCE


def _top(scored: list) -> list:
    """The best significant, admitted candidate: the highest score; among those within TIE of
    it, the one that closes most of the common gap metric (candidates on one channel that
    explain it equally well, e.g. a string and a gear play, differ in how well they predict u)."""
    sig = [e for e in scored if e[1]["significant"] and _admitted(e)]
    if not sig:
        return []
    best = sig[0][1]["score"]
    return [max((e for e in sig if e[1]["score"] >= best - TIE), key=lambda e: e[2])]


def _drift_beside(f: Fitted, floors_closed: float | None) -> bool:
    """A drift refitted beside a first effect: it removes more than DRIFT_SECOND_FLOORS null
    floors of its channel and its viscous friction falls."""
    falls = (f.params.get("fall_per_min") or 0.0) > 0.0
    return bool(falls and floors_closed is not None and floors_closed > DRIFT_SECOND_FLOORS)


def _clean(v):
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    if isinstance(v, np.generic):
        return _clean(v.item())
    return v


def _velocity_prediction_ms(rec: Recording, u_hat: np.ndarray, J: float = J_PRIME) -> float:
    """Mean square error [rps^2] of a HORIZON_S open-loop velocity prediction along the
    measured path: the integral of the current residual over the horizon, / J'."""
    m = max(1, round(HORIZON_S * rec.rate_hz))
    r = np.where(rec.moving, rec.u - u_hat, 0.0)
    c = np.concatenate([[0.0], np.cumsum(r) * rec.dt_s])
    err = (c[m:] - c[:-m]) / J
    held = (~rec.fit)[: len(err)]
    return ms(err[held])


def diagnose(
    tr: Trace, device: str = "cpu", progress=None, closed_loop: bool = True, keep_series: bool = False
) -> dict:
    """The whole diagnosis of one recording; ``progress(fraction, text)`` is told how far it is."""
    t0 = time.perf_counter()
    say = progress or (lambda f, s: None)
    say(0.0, "preparing")
    rec = prepare(tr)
    say(0.05, "re-identifying the nominal model")
    nom = fit_nominal(rec, rec.fit)
    u_ds = DATASHEET.predict(rec.omega, rec.domega)
    u_nom = nom.predict(rec.omega, rec.domega)
    ms_ds, ms_nom = gap_ms(rec, u_ds), gap_ms(rec, u_nom)
    say(0.15, "fitting the candidates")
    cands = _candidates(rec, nom, device)
    say(0.45, "measuring the noise floor on a null recording")
    run = _nominal_run(rec, nom)
    null = None if run is None else _null_recording(rec, run)
    floors: dict[str, tuple[float, float]] = {}
    null_floor = None
    if null is not None:
        nom0 = fit_nominal(null, null.fit)
        null_floor = gap_ms(null, nom0.predict(null.omega, null.domega))
        for name, f in _candidates(null, nom0, device, only=set(cands)).items():
            floors[name] = (f.channel_before, f.channel_after)
    else:
        for name, f in cands.items():
            if f.channel == "u":
                floors[name] = _surrogate_floor(rec, f, u_nom)
    say(0.7, "ranking")
    n_eff = float(np.sum(rec.moving & ~rec.fit)) / correlation_samples(rec.u - u_nom)
    scored = []
    for name, f in cands.items():
        shrink = 1.0 - gap_ms(rec, f.u_hat) / ms_nom if ms_nom > 0 else 0.0
        scored.append((f, _score(f, floors.get(name), n_eff, shrink), shrink))
    scored.sort(key=lambda e: (e[1]["significant"], e[1]["score"]), reverse=True)
    found = _top(scored)
    if not found:  # two effects may each hide the other: try the leading u candidates in pairs
        found = _pair(rec, nom, scored, floors, n_eff, ms_nom, device)
        if found and gap_ms(rec, found[-1][0].u_hat) > (1.0 + SECOND_TOLERANCE) * ms_nom:
            found = []  # a pair that grows the common gap is not admitted either
    tried2: list[dict] = []  # the second effects weighed, for the JSON
    if len(found) == 1:  # a second effect on what is left, fitted along with the first one
        f1 = found[0][0]
        if f1.channel == "u" and f1.name != "dynamic_friction":
            rec2 = replace_u(rec, rec.u, known=f1.extra["columns"])
            joint = True
        else:  # the first effect's correction taken as known
            rec2 = replace_u(rec, rec.u - (f1.u_hat - u_nom))
            joint = False
        u_names = {n for n, f in cands.items() if f.channel == "u" and n != f1.name}
        again = _candidates(rec2, nom, device, only=u_names)
        ms1 = gap_ms(rec, f1.u_hat)
        best2 = None
        for f, sc, _ in scored:
            if f.name == f1.name or (not sc["significant"] and f.name not in again):
                continue
            if f.name in again:  # u channel: refitted with the first effect
                g = again[f.name]
                f2u = g.u_hat if joint else g.u_hat + (f1.u_hat - u_nom)
                sh2 = 1.0 - gap_ms(rec, f2u) / ms_nom
                cand = (replace(g, u_hat=f2u), _score(g, floors.get(f.name), n_eff, sh2), sh2)
            else:  # its own channel is untouched by the first effect
                f2u = f.u_hat + (f1.u_hat - u_nom)
                sh2 = 1.0 - gap_ms(rec, f2u) / ms_nom
                cand = (replace(f, u_hat=f2u), sc, sh2)
            gain = ms1 - gap_ms(rec, cand[0].u_hat)
            # on the first one's channel a second effect must close more; elsewhere it must not
            # open the gap again (see SECOND_TOLERANCE)
            slack = 0.0 if f.channel == f1.channel else SECOND_TOLERANCE * ms_nom
            c2 = cand[1]
            closed = c2["channel_before"] - c2["channel_after"]
            floors_closed = closed / c2["null_floor"] if c2.get("null_floor") else None
            tried2.append({"name": f.name, "score": c2["score"], "channel_score": c2["channel_score"],
                           "null_floors_closed": floors_closed, "significant": c2["significant"],
                           "gain_A2": float(gain), "heldout_shrink": float(cand[2]),
                           "params": cand[0].params})  # fmt: skip
            if f.name == "thermal_drift" and not c2["significant"] and _drift_beside(cand[0], floors_closed):
                cand = (cand[0], {**c2, "significant": True, "by": "DRIFT_SECOND_FLOORS"}, cand[2])
                tried2[-1].update(significant=True, by="DRIFT_SECOND_FLOORS")
            if cand[1]["significant"] and gain > -slack and (best2 is None or cand[1]["score"] > best2[1]["score"]):
                best2 = cand
        if best2 is not None:
            found.append(best2)
    u_after = found[-1][0].u_hat if found else u_nom  # the last one found carries the ones before
    ms_after = gap_ms(rec, u_after)
    say(0.75, "checking the refit and fitting the remainder")
    from stribeck.core.diagnosis.closedloop import nominal_with
    from stribeck.core.diagnosis.remainder import fit_remainder
    from stribeck.core.diagnosis.verdict import FLOOR_FACTOR, held_refit, held_scores, plausibility, verdict

    found_f = [f for f, _, _ in found]
    u_corr = rec.u.copy()
    for f in found_f:
        if f.extra.get("correction") is not None:
            u_corr = u_corr - f.extra["correction"]
    found_names = [f.name for f in found_f]
    plaus = plausibility(rec, u_corr, nominal_with(rec, found_f) if found_f else nom, null_floor, found_names)
    plaus.pop("held")
    against_held = held_scores(rec, cands, held_refit(rec, rec.u, nom.omega_s_rps))
    plaus["gap_held_refit"] = against_held["gap_held_refit"]
    lugre = bool(found) and found[-1][0].extra.get("correction") is None  # no additive correction
    if plaus["implausible"] and not lugre:
        # the free refit absorbed part of the gap, and a refit held to the tolerances pushes its
        # parameters onto their bounds: the remainder is taken against the datasheet's curve,
        # whose unit spread the library's constant, sign(omega) and omega terms carry
        r_rem = u_corr - DATASHEET.predict(rec.omega, rec.domega)
        against = "the datasheet's model (the refit moved beyond its tolerances), with the found effects"
    else:
        r_rem = rec.u - u_after
        against = "the re-identified model with the found effects"
    rem = fit_remainder(rec, r_rem)
    rem.pop("u_correction", None)
    rem["against"] = against
    rem["above_floor"] = bool(null_floor is None or gap_ms(rec, rec.u - r_rem) > FLOOR_FACTOR * null_floor)
    rem["locations"] = locate.locations(rec, metric_residual(rec, r_rem))["top"]
    verd = verdict(found_names, ms_nom, ms_after, null_floor, plaus, rem, against_held["shrink"])
    say(0.8, "locating the gap")
    where = locate.locations(rec, metric_residual(rec, rec.u - u_nom))
    where_after = locate.locations(rec, metric_residual(rec, rec.u - u_after))
    found_set = {f.name for f in found_f}
    effects = []
    for f, sc, shrink in scored:
        e = {"name": f.name, "params": f.params, "heldout_shrink": shrink, **sc}
        e["heldout_shrink_held"] = against_held["shrink"].get(f.name)
        if sc["significant"] and shrink < 0.0:
            e["note"] = (
                f"closes {sc['channel_score']:.2f} of the explainable gap on its own channel ({f.channel})"
                f" but {shrink:.2f} of the common u gap"
            )
        if sc["significant"] and f.name not in found_set and not _admitted((f, sc, shrink)):
            e["rejected"] = f"not found: it grows the common u gap (shrink {shrink:.2f} < -{SECOND_TOLERANCE:g})"
        effects.append(e)
    doc = {
        "verdict": verd,
        "outside_catalogue": verd["outside_catalogue"],
        "explained_share": verd["explained_share"],
        "remainder": rem,
        "plausibility": plaus,
        "second_effect_candidates": tried2,
        "top_effect": found[0][0].name if found else None,
        "found": [f.name for f, _, _ in found],
        "effects": effects,
        "gap": {
            "metric": (
                f"mean square of the current residual u - u_hat, low-passed at {METRIC_LOWPASS_HZ:g} Hz,"
                " over held-out moving samples [A^2]"
            ),
            "datasheet": ms_ds,
            "before": ms_nom,
            "after": ms_after,
            "unexplained": ms_after / ms_nom if ms_nom > 0 else None,
            "velocity_prediction": {
                "horizon_s": HORIZON_S,
                "before_rps2": _velocity_prediction_ms(rec, u_nom),
                "after_rps2": _velocity_prediction_ms(rec, u_after),
            },
            "standstill_samples_excluded": float(np.mean(~rec.moving)),
            "heldout_fraction": float(np.mean(~rec.fit)),
            "null_floor": null_floor,
        },
        "locations": where["top"],
        "location_map": where["all"],
        "locations_after": where_after["all"],
        "nominal": {
            "datasheet": DATASHEET.to_json(),
            "refit": nom.to_json(),
            "gap_datasheet": ms_ds,
            "gap_refit": ms_nom,
        },
        "not_excited": locate.not_excited(rec),
        "recording": {
            "samples": rec.n,
            "duration_s": float(rec.t[-1] - rec.t[0]),
            "rate_hz": rec.source_rate_hz,
            "protocol": rec.protocol,
            "source": rec.meta.get("source"),
            "columns": [c for c in ("theta", "x", "i", "omega_ref") if rec.has(c)],
        },
        "noise_floor": "null recording" if null is not None else "time-shifted surrogates",
    }
    if closed_loop and rec.protocol is not None:
        say(0.85, "re-simulating the closed loop")
        from stribeck.core.diagnosis.closedloop import closed_loop_check

        doc["closed_loop"] = closed_loop_check(rec, nom, [f for f, _, _ in found], before=run)
    else:
        doc["closed_loop"] = None
    series = None
    if keep_series:
        series = {
            "t": rec.t, "omega": rec.omega, "u": rec.u, "theta": rec.theta, "x": rec.x, "moving": rec.moving,
            "fit": rec.fit, "u_nominal": u_nom, "u_after": u_after,
        }  # fmt: skip
    if doc["closed_loop"] is not None:
        cl = doc["closed_loop"]
        sim = {"omega_sim_before": cl.pop("omega_sim_before"), "omega_sim_after": cl.pop("omega_sim_after")}
        if series is not None:
            series.update(sim)
    doc["elapsed_s"] = time.perf_counter() - t0
    say(1.0, "done")
    doc = _clean(doc)
    if series is not None:
        doc["_series"] = series
    return doc
