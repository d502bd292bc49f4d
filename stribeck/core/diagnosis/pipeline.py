"""``stribeck diagnose``: where the simulation departs from a recording, which unmodelled
effect causes it, and how much of the gap closes once it is added.

:func:`diagnose` is a pipeline of steps, each a function from data to data in its module and
testable alone: prepare the recording (:mod:`.data`), re-identify the nominal model and fit the
candidates (:mod:`.scoring`, :mod:`.candidates`), measure what they remove on a null recording
and score them against it (:mod:`.scoring`), select the effects found (:mod:`.selection`), name
those the recording cannot tell from them (:mod:`.groups`), check the refit and fit the
remainder (:func:`refit_check`, :func:`remainder_of`), give the verdict (:mod:`.verdict`),
locate the gap (:mod:`.locate`) and check the closed loop (:mod:`.closedloop`). It returns a
:class:`~.result.Diagnosis`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from stribeck.core.diagnosis import locate
from stribeck.core.diagnosis.closedloop import closed_loop_check, found_entries, nominal_with
from stribeck.core.diagnosis.data import METRIC_LOWPASS_HZ, Recording, metric_residual, ms, prepare
from stribeck.core.diagnosis.groups import alike
from stribeck.core.diagnosis.limits import Limits
from stribeck.core.diagnosis.nominal import DATASHEET, J_PRIME, gap_ms
from stribeck.core.diagnosis.remainder import fit_remainder
from stribeck.core.diagnosis.result import Diagnosis, Series
from stribeck.core.diagnosis.scoring import Baseline, NoiseFloor, Ranking, fit_candidates, noise_floor, rank, reidentify
from stribeck.core.diagnosis.selection import SECOND_TOLERANCE, Selection, admitted, select
from stribeck.core.diagnosis.verdict import FLOOR_FACTOR, held_refit, held_scores, plausibility, verdict
from stribeck.core.trace import Trace

HORIZON_S = 0.02
"""the short-horizon velocity prediction [s]"""


@dataclass(frozen=True, slots=True)
class RefitCheck:
    """Whether the re-identified model stayed plausible with the found effects, and the
    candidates' shrinks against a refit held to the unit's tolerances."""

    plausibility: dict
    held: dict
    """:func:`~.verdict.held_scores`: ``shrink`` per candidate and ``gap_held_refit``"""
    u_corrected: np.ndarray
    """the recording's current less the found effects' additive corrections [A]"""


def refit_check(rec: Recording, base: Baseline, cands: dict, sel: Selection, floor: NoiseFloor) -> RefitCheck:
    """The refit's plausibility with the found effects' corrections taken out, and every
    candidate scored against the refit held to the unit's tolerances."""
    u_corr = rec.u.copy()
    for f in sel.fitted:
        if f.extra.get("correction") is not None:
            u_corr = u_corr - f.extra["correction"]
    nom_found = nominal_with(rec, sel.fitted) if sel.fitted else base.nominal
    plaus = plausibility(rec, u_corr, nom_found, floor.gap, sel.names)
    plaus.pop("held")
    held = held_scores(rec, cands, held_refit(rec, rec.u, base.nominal.omega_s_rps))
    plaus["gap_held_refit"] = held["gap_held_refit"]
    return RefitCheck(plaus, held, u_corr)


def remainder_of(rec: Recording, sel: Selection, check: RefitCheck, u_after: np.ndarray, floor: NoiseFloor) -> dict:
    """What the found effects leave, in named physical terms, and where it lies."""
    # an effect without an additive correction (bristles, a contact) is not in u_corrected
    uncorrected = any(f.extra.get("correction") is None for f in sel.fitted)
    if check.plausibility["implausible"] and not uncorrected:
        # the free refit absorbed part of the gap, and a refit held to the tolerances pushes its
        # parameters onto their bounds: the remainder is taken against the datasheet's curve,
        # whose unit spread the library's constant, sign(omega) and omega terms carry
        r_rem = check.u_corrected - DATASHEET.predict(rec.omega, rec.domega)
        against = "the datasheet's model (the refit moved beyond its tolerances), with the found effects"
    else:
        r_rem = rec.u - u_after
        against = "the re-identified model with the found effects"
    rem = fit_remainder(rec, r_rem)
    rem.pop("u_correction", None)
    rem["against"] = against
    rem["above_floor"] = bool(floor.gap is None or gap_ms(rec, rec.u - r_rem) > FLOOR_FACTOR * floor.gap)
    rem["locations"] = locate.locations(rec, metric_residual(rec, r_rem))["top"]
    return rem


def _velocity_prediction_ms(rec: Recording, u_hat: np.ndarray, J: float = J_PRIME) -> float:
    """Mean square error [rps^2] of a HORIZON_S open-loop velocity prediction along the
    measured path: the integral of the current residual over the horizon, / J'."""
    m = max(1, round(HORIZON_S * rec.rate_hz))
    r = np.where(rec.moving, rec.u - u_hat, 0.0)
    c = np.concatenate([[0.0], np.cumsum(r) * rec.dt_s])
    err = (c[m:] - c[:-m]) / J
    held = (~rec.fit)[: len(err)]
    return ms(err[held])


def effect_entries(ranking: Ranking, sel: Selection, held: dict) -> list[dict]:
    """Every candidate as the JSON lists it, in the ranking's order."""
    found_set = set(sel.names)
    effects = []
    for f, sc, shrink in ranking.scored:
        e = {"name": f.name, "params": f.params, "heldout_shrink": shrink, **sc}
        e["heldout_shrink_held"] = held["shrink"].get(f.name)
        if sc["significant"] and shrink < 0.0:
            e["note"] = (
                f"closes {sc['channel_score']:.2f} of the explainable gap on its own channel ({f.channel})"
                f" but {shrink:.2f} of the common u gap"
            )
        if sc["significant"] and f.name not in found_set and not admitted((f, sc, shrink)):
            e["rejected"] = f"not found: it grows the common u gap (shrink {shrink:.2f} < -{SECOND_TOLERANCE:g})"
        effects.append(e)
    return effects


def gap_summary(rec: Recording, base: Baseline, u_after: np.ndarray, floor: NoiseFloor) -> dict:
    """The gap metric before and after the found effects [A^2], and the velocity they predict."""
    ms_nom, ms_after = base.gap_nominal, gap_ms(rec, u_after)
    return {
        "metric": (
            f"mean square of the current residual u - u_hat, low-passed at {METRIC_LOWPASS_HZ:g} Hz,"
            " over held-out moving samples [A^2]"
        ),
        "datasheet": base.gap_datasheet,
        "before": ms_nom,
        "after": ms_after,
        "unexplained": ms_after / ms_nom if ms_nom > 0 else None,
        "velocity_prediction": {
            "horizon_s": HORIZON_S,
            "before_rps2": _velocity_prediction_ms(rec, base.u_nominal),
            "after_rps2": _velocity_prediction_ms(rec, u_after),
        },
        "standstill_samples_excluded": float(np.mean(~rec.moving)),
        "heldout_fraction": float(np.mean(~rec.fit)),
        "null_floor": floor.gap,
    }


def recording_summary(rec: Recording) -> dict:
    return {
        "samples": rec.n,
        "duration_s": float(rec.t[-1] - rec.t[0]),
        "rate_hz": rec.source_rate_hz,
        "protocol": rec.protocol,
        "source": rec.meta.get("source"),
        "columns": [c for c in ("theta", "x", "i", "omega_ref") if rec.has(c)],
    }


def nominal_summary(base: Baseline) -> dict:
    return {
        "datasheet": DATASHEET.to_json(),
        "refit": base.nominal.to_json(),
        "gap_datasheet": base.gap_datasheet,
        "gap_refit": base.gap_nominal,
    }


def _closed_loop(rec, base, sel, floor, closed_loop: bool, say) -> tuple[dict | None, dict]:
    """The closed-loop check (None without a protocol or when not asked) and its simulated
    velocities, which go to the series, not the JSON."""
    if not (closed_loop and rec.protocol is not None):
        return None, {}
    say(0.85, "re-simulating the closed loop")
    cl = closed_loop_check(rec, base.nominal, sel.fitted, before=floor.run)
    return cl, {"omega_sim_before": cl.pop("omega_sim_before"), "omega_sim_after": cl.pop("omega_sim_after")}


def _series(rec: Recording, base: Baseline, u_after: np.ndarray, sims: dict) -> Series:
    return Series(rec.t, rec.omega, rec.u, rec.theta, rec.x, rec.moving, rec.fit, base.u_nominal, u_after, **sims)


def diagnose(
    tr: Trace, device: str = "cpu", progress=None, closed_loop: bool = True, keep_series: bool = False
) -> Diagnosis:
    """The whole diagnosis of one recording; ``progress(fraction, text)`` is told how far it is;
    with ``keep_series`` the Diagnosis holds the signals the report draws."""
    t0 = time.perf_counter()
    say = progress or (lambda f, s: None)
    say(0.0, "preparing")
    rec, limits = prepare(tr), Limits()
    say(0.05, "re-identifying the nominal model")
    base = reidentify(rec)
    say(0.15, "fitting the candidates")
    cands = fit_candidates(rec, base.nominal, device, limits=limits)
    say(0.45, "measuring the noise floor on a null recording")
    floor = noise_floor(rec, base, cands, device, limits)
    if floor.null is not None:  # a candidate without its floor cannot be judged
        cands = {n: f for n, f in cands.items() if n in floor.by_candidate}
    say(0.7, "ranking")
    ranking = rank(rec, base, cands, floor)
    sel = select(rec, base, cands, ranking, floor, device, limits)
    u_after = sel.u_after(base)
    groups = alike(rec, base, ranking, sel.names)
    say(0.75, "checking the refit and fitting the remainder")
    check = refit_check(rec, base, cands, sel, floor)
    rem = remainder_of(rec, sel, check, u_after, floor)
    verd = verdict(sel.names, base.gap_nominal, gap_ms(rec, u_after), floor.gap, check.plausibility, rem,
                   check.held["shrink"], groups)  # fmt: skip
    say(0.8, "locating the gap")
    where = locate.locations(rec, metric_residual(rec, rec.u - base.u_nominal))
    where_after = locate.locations(rec, metric_residual(rec, rec.u - u_after))
    effects = effect_entries(ranking, sel, check.held)
    gap = gap_summary(rec, base, u_after, floor)
    cl, sims = limits.attempt("closed loop", "no closed-loop check",
                              lambda: _closed_loop(rec, base, sel, floor, closed_loop, say), (None, {}))  # fmt: skip
    elapsed_s = time.perf_counter() - t0
    say(1.0, "done")
    return Diagnosis(
        verdict=verd,
        remainder=rem,
        plausibility=check.plausibility,
        second_effect_candidates=sel.second_tried,
        found=tuple(sel.names),
        found_effects=found_entries(sel.found, lambda u: base.shrink(rec, u)),
        inseparable=groups,
        effects=effects,
        gap=gap,
        locations=where["top"],
        location_map=where["all"],
        locations_after=where_after["all"],
        nominal=nominal_summary(base),
        not_excited=locate.not_excited(rec),
        recording=recording_summary(rec),
        noise_floor=floor.kind,
        closed_loop=cl,
        limits=limits.to_json(),
        elapsed_s=elapsed_s,
        series=_series(rec, base, u_after, sims) if keep_series else None,
    )
