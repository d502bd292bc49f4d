"""``stribeck compare``: the compensations side by side on one rig and one task, RMS of the
velocity error per cycle (the paper's criterion), with its targets measured in the same run
against the paper's NFL (``targets``): the best compensation at least 30 % below it, every
NFL-based one stable and without a trip, and the adaptive NFL back within 10 % of its
pre-change RMS within 5 cycles of a payload step.

Rows (labels of the JSON's ``controller``):

| label | controller | what it knows of the rig |
| --- | --- | --- |
| ``pid`` | pid | nothing (the paper's baseline) |
| ``nfl-paper`` | nfl | the paper's weights (eq. 3.8) |
| ``nfl-trained`` | nfl | the network trained on this rig: identify under PI on it, then Levenberg-Marquardt |
| ``nfl_adaptive`` | nfl_adaptive | the paper's weights, adapted online (where the project has it) |
| ``lugre`` | lugre | a LuGre observer: the identification's static curve, the presliding test's bristles |
| ``nfl_informed`` | nfl | a gap-probe recording of this rig, diagnosed: :mod:`stribeck.core.experiments.informed` |
"""

from __future__ import annotations

import math
from dataclasses import asdict, replace
from functools import lru_cache

import numpy as np

from stribeck.core.errors import ParameterError
from stribeck.core.experiments.tasks import Task, check_task, make_task, plant_changes
from stribeck.core.experiments.track import TrackResult, track
from stribeck.core.params import GAIN_SETS, NOMINAL_RIG, TRIP_LIMITS

ROWS = ("pid", "nfl-paper", "nfl-trained", "nfl_adaptive", "lugre", "nfl_informed")
CONTROLLER_OF = {
    "pid": "pid",
    "nfl-paper": "nfl",
    "nfl-trained": "nfl",
    "nfl_adaptive": "nfl_adaptive",
    "lugre": "lugre",
    "nfl_informed": "nfl",
}
NFL_BASED = ("nfl-paper", "nfl-trained", "nfl_adaptive", "lugre", "nfl_informed")
"""the compensations the stability target is about (the PID is left out: it is the baseline, not a compensation)"""
PRE_CYCLES = slice(5, 10)
"""the payload target's pre-change RMS: the mean of cycles 5-9"""
RECOVER_CYCLES = 5
RECOVER_WITHIN = 0.10
REFERENCES = ("pid", "nfl-paper")
"""the rows that keep the paper's gains whatever ``outer`` says: what the others are measured against"""
FOLLOW_FRACTION = 0.5
"""a run whose error keeps more than this share of the reference's own RMS does not follow it
(standing still keeps all of it); above all of it, the loop is unstable"""


def trip_of(result: TrackResult, limits=TRIP_LIMITS, rig=NOMINAL_RIG) -> str | None:
    """Which of the server's protective trips the run would have set off (None: none)."""
    from stribeck.core.trips import scan_block

    tr = result.trace
    finite, w_max, outward, end_stop, longest, _, peak, _ = scan_block(
        tr["omega"], tr["u"], tr["theta"], tr["x"], tr["friction_hat"], tr["error"],
        limits.travel_limit_m, rig.stroke_rev, limits.following_error_rps, rig.i_max_A, 0, 0,
    )  # fmt: skip
    dt = rig.dt_s
    if not finite:
        return "non-finite"
    if w_max > limits.overspeed_rps:
        return f"overspeed ({w_max:.1f} rps)"
    if end_stop:
        return "end stop"
    if outward:
        return "soft travel limit"
    if longest * dt > limits.following_error_s:
        return f"following error ({longest * dt:.2f} s above {limits.following_error_rps:g} rps)"
    if peak * dt > limits.saturation_s:
        return f"current at the clamp ({peak * dt:.2f} s)"
    return None


def available(label: str) -> str | None:
    """Why a row cannot run in this project (None: it can)."""
    from stribeck.core.names import CONTROLLERS

    c = CONTROLLER_OF[label]
    if c not in CONTROLLERS:
        return f"controller {c} does not exist in this project yet (stribeck/core/names.py CONTROLLERS)"
    return None


def _gains(controller: str, gain_set: str):
    return GAIN_SETS[gain_set].get(controller)


@lru_cache(maxsize=4)
def _identification(standin):
    """The identification on the rig (for nfl-trained and lugre; kept for the other gain set)."""
    from stribeck.core.experiments.identify import identify
    from stribeck.core.loop import ClosedLoop, LoopConfig

    return identify(ClosedLoop(LoopConfig(controller="pi", standin=standin)) if standin is not None else None)


def _lugre_gains(standin, gain_set: str):
    """LuGre's gains from the identification's static curve and the presliding test on the rig;
    without presliding (a Karnopp rig), the default bristles and the datasheet's curve, and why."""
    from stribeck.core.experiments.presliding import lugre_gains, presliding_test, static_curve

    ident = _identification(standin)
    curve = static_curve(ident.omega_rps, ident.current_A)
    pre = presliding_test(standin, curve.F_S_A, curve.F_v_A_per_rps)
    if not pre.presliding:
        return GAIN_SETS[gain_set]["lugre"], pre.message + " (here: the datasheet's curve and default bristles)"
    return lugre_gains(curve, pre, gain_set), pre.message


@lru_cache(maxsize=4)
def _informed(standin, seed: int):
    """(settings, diagnosis) of the stand-in's gap-probe recording (kept for the other gain set and tasks)"""
    from stribeck.core.diagnosis.pipeline import diagnose
    from stribeck.core.experiments.informed import informed_from_diagnosis
    from stribeck.core.recording.record import record
    from stribeck.core.standin import Standin

    unit = standin if standin is not None else Standin.unit((), spread=None, name="nominal")
    doc = diagnose(record("gap-probe", unit, seed=seed)).to_json()
    return informed_from_diagnosis(doc), doc


def run_row(
    label: str, task: Task, standin, gain_set: str, cycles: int, seed: int, outer: tuple | None = None
) -> tuple[TrackResult, dict]:
    """Track ``task`` with the compensation ``label``; returns the result and what the row adds
    to the JSON (its weights, what the diagnosis found). ``outer``: (kp [1/s^2], kv [1/s]) of
    the outer loop for every row but the references (pid, nfl-paper: the paper's as it is)."""
    from stribeck.core.network.model import PAPER_WEIGHTS, weights_to_json

    changes = plant_changes(task, standin)
    kw = dict(gain_set=gain_set, cycles=cycles, reference=task.reference, standin=standin, changes=changes)

    def gains(g):
        return g if outer is None or label in REFERENCES else replace(g, kp=float(outer[0]), kv=float(outer[1]))

    if label == "nfl-trained":
        from stribeck.core.experiments.train import train

        w = train(_identification(standin), baselines=False).lm.weights
        return track("nfl", gains(_gains("nfl", gain_set)), w, **kw), {"weights": weights_to_json(w)}
    if label == "lugre":
        g, note = _lugre_gains(standin, gain_set)
        g = gains(g)
        return track("lugre", g, **kw), {"gains_used": asdict(g), "note": note}
    if label == "nfl_informed":
        inf, doc = _informed(standin, seed)
        kw["reference"] = inf.reference(task.reference, cycles * task.period_s)
        g = gains(_gains("nfl", gain_set))
        r = track("nfl", g, inf.weights, J_hat_A_per_rps2=inf.J_hat_A_per_rps2, cogging_ff=inf.cogging_ff, **kw)
        return r, {"diagnosis_found": doc["found"], "informed": inf.to_json()}
    c = CONTROLLER_OF[label]
    return track(c, gains(_gains(c, gain_set)), PAPER_WEIGHTS, **kw), {}


def _recovery(rms: np.ndarray, at: int) -> dict | None:
    """The payload target: cycles after the change until the RMS is back within 10 % of its
    pre-change mean (cycles 5-9) and stays there."""
    if rms.size <= at or at < PRE_CYCLES.stop:
        return None
    pre = float(np.mean(rms[PRE_CYCLES]))
    ok = rms[at:] <= (1 + RECOVER_WITHIN) * pre
    after = next((k for k in range(ok.size) if ok[k:].all()), None)
    return {
        "pre_rms_rps": pre,
        "cycles_to_recover": after,
        "recovered": after is not None and after <= RECOVER_CYCLES,
    }


def rig_label(standin) -> str:
    """nominal, the scenario's name, or the effects of a stand-in without one (``standin-cogging``)."""
    if standin is None:
        return "nominal"
    if standin.name == "standin" and standin.effects:
        return "standin-" + "+".join(e.name for e in standin.effects)
    return standin.name


def check(task: str, gain_set: str, rows) -> None:
    """Refuse a bad task, gain set or row label with a clear message."""
    check_task(task)
    if gain_set not in GAIN_SETS:
        raise ParameterError(f"unknown gain set {gain_set!r}; choose sim or exp")
    bad = [r for r in rows if r not in ROWS]
    if bad or not rows:
        raise ParameterError(f"unknown row {bad[0] if bad else ''!r}; choose from {', '.join(ROWS)}")


def compare(
    standin=None,
    task: str = "paper",
    gain_set: str = "exp",
    cycles: int = 20,
    rows=ROWS,
    seed: int = 0,
    progress=None,
    outer: tuple | None = None,
) -> tuple[dict, dict[str, TrackResult]]:
    """Run every row of ``rows`` that this project has on ``standin`` (None: the nominal rig);
    returns the JSON document and the results by label (for the figures). ``progress(label)``
    is told before each row. ``outer``: (kp [1/s^2], kv [1/s]) for the compensations' outer
    loop (not the references')."""
    check(task, gain_set, rows)
    if outer is not None and not (len(outer) == 2 and all(math.isfinite(v) and v >= 0 for v in outer)):
        raise ParameterError(f"the outer loop needs two finite gains >= 0 (kp [1/s^2], kv [1/s]), got {outer!r}")
    t = make_task(task, cycles)
    if t.payload_step_cycle is not None and standin is None:
        from stribeck.core.standin import Standin

        standin = Standin.unit((), spread=None, noise=False, name="nominal")  # the nominal loop, bit for bit
    say = progress or (lambda label: None)
    out, results, left = [], {}, []
    for label in rows:
        why = available(label)
        if why is not None:
            left.append({"controller": label, "reason": why})
            continue
        say(label)
        r, extra = run_row(label, t, standin, gain_set, cycles, seed, outer)
        results[label] = r
        trip = trip_of(r)
        ref_rms = float(np.sqrt(np.mean(r.trace["omega_ref"] ** 2)))
        row = {
            "controller": label,
            "controller_id": CONTROLLER_OF[label],
            "mean_rms_rps": r.mean_rms_rps,
            "rms_per_cycle_rps": r.cycle_rms_rps.tolist(),
            "trip": trip,
            "reference_rms_rps": ref_rms,
            "stable": trip is None and math.isfinite(r.mean_rms_rps) and r.mean_rms_rps < ref_rms,
            "follows": trip is None and r.mean_rms_rps < FOLLOW_FRACTION * ref_rms,
            **extra,
        }
        if t.payload_step_cycle is not None:
            row["recovery"] = _recovery(r.cycle_rms_rps, t.payload_step_cycle)
        out.append(row)
    doc = {
        "rig": rig_label(standin),
        "effects": {} if standin is None else {e.name: e.params() for e in standin.effects},
        "task": task,
        "gains": gain_set,
        "outer_loop": None if outer is None else {"kp": float(outer[0]), "kv": float(outer[1])},
        "cycles": cycles,
        "period_s": t.period_s,
        "seed": seed,
        "rows": out,
        "left_out": left,
    }
    doc["targets"] = targets(doc)
    return doc, results


def targets(doc: dict) -> dict:
    """The targets as measured in this run, against the paper's NFL on the same rig and task: the
    best following compensation 30 % below it, the NFL-based ones stable, the adaptive NFL
    recovering from a payload step."""
    rows = {r["controller"]: r for r in doc["rows"]}
    out = {}
    ref = rows.get("nfl-paper")
    comp = [r for r in doc["rows"] if r["controller"] not in ("pid", "nfl-paper") and r["follows"]]
    if ref is not None:
        out["not_following"] = [r["controller"] for r in doc["rows"] if not r["follows"]]
    if ref is not None and comp:
        best = min(comp, key=lambda r: r["mean_rms_rps"])
        out["best"] = best["controller"]
        out["best_below_nfl_paper"] = 1.0 - best["mean_rms_rps"] / ref["mean_rms_rps"]
        out["best_30pct_below_nfl_paper"] = out["best_below_nfl_paper"] >= 0.30
    out["nfl_based_stable"] = all(r["stable"] for r in doc["rows"] if r["controller"] in NFL_BASED)
    out["unstable"] = [r["controller"] for r in doc["rows"] if r["controller"] in NFL_BASED and not r["stable"]]
    if "nfl_adaptive" in rows and rows["nfl_adaptive"].get("recovery"):
        out["adaptive_recovers"] = rows["nfl_adaptive"]["recovery"]["recovered"]
    return out


def format_compare(doc: dict) -> str:
    """The table: one row per compensation, mean RMS, against the paper's NFL, a few cycles."""
    n = doc["cycles"]
    show = sorted({0, 1, n // 2 - 1, n // 2, n - 1} & set(range(n)))
    ref = next((r["mean_rms_rps"] for r in doc["rows"] if r["controller"] == "nfl-paper"), None)
    head = f"{'compensation':14}{'mean RMS':>10}{'vs nfl-paper':>14}" + "".join(f"{'c' + str(k):>8}" for k in show)
    lines = [
        f"compare on {doc['rig']}, task {doc['task']}, {doc['gains']} gains, {n} cycles of {doc['period_s']:.2f} s"
        " - RMS velocity error per cycle [rps]",
        head,
    ]
    for r in doc["rows"]:
        vs = f"{100 * (r['mean_rms_rps'] / ref - 1):+.1f} %" if ref else "-"
        cyc = "".join(f"{r['rms_per_cycle_rps'][k]:8.3f}" for k in show)
        flag = "" if r["follows"] else "  does not follow"
        flag = flag if r["stable"] else f"  UNSTABLE{' (' + r['trip'] + ')' if r['trip'] else ''}"
        lines.append(f"{r['controller']:14}{r['mean_rms_rps']:10.3f}{vs:>14}{cyc}{flag}")
    for r in doc["left_out"]:
        lines.append(f"{r['controller']:14}left out: {r['reason']}")
    t = doc["targets"]
    if "best" in t:
        lines.append(
            f"best: {t['best']}, {100 * t['best_below_nfl_paper']:.1f} % below nfl-paper "
            f"(target 30 %: {'met' if t['best_30pct_below_nfl_paper'] else 'not met'})"
        )
    elif "not_following" in t:
        lines.append("best: none of the compensations follows the reference (target 30 %: not met)")
    lines.append(
        "NFL-based all stable, no trip: " + ("yes" if t["nfl_based_stable"] else "no: " + ", ".join(t["unstable"]))
    )
    for r in doc["rows"]:
        rec = r.get("recovery")
        if rec:
            k = rec["cycles_to_recover"]
            lines.append(
                f"{r['controller']}: pre-change RMS {rec['pre_rms_rps']:.3f} rps, back within 10 % "
                + (f"{k} cycles after the step" if k is not None else "never")
            )
    return "\n".join(lines)


def figures(folder, doc: dict, results: dict[str, TrackResult]) -> list:
    """Error over one cycle (the last) and RMS per cycle, one line per compensation (PNG)."""
    from pathlib import Path

    from stribeck.core.plots import _plt

    plt = _plt()
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    o = doc.get("outer_loop")
    stem = f"compare_{doc['rig']}_{doc['task']}_{doc['gains']}" + ("_outer" if o else "")
    T, n = doc["period_s"], doc["cycles"]
    title = f"{doc['rig']}, task {doc['task']}, {doc['gains']} gains" + (
        f"; compensations' kp {o['kp']:g}, kv {o['kv']:g}" if o else ""
    )
    fig, ax = plt.subplots(figsize=(9, 4))
    for label, r in results.items():
        tr = r.trace.window((n - 1) * T, n * T)
        ax.plot(tr["t"] - (n - 1) * T, tr["error"], lw=0.9, label=f"{label} ({r.cycle_rms_rps[-1]:.3f} rps)")
    others = [r for label, r in results.items() if label != "pid"]
    if "pid" in results and others:  # the PID's error would flatten the others': clip it
        top = max(float(np.abs(r.trace.window((n - 1) * T, n * T)["error"]).max()) for r in others)
        ax.set_ylim(-1.3 * top, 1.3 * top)
    ax2 = ax.twinx()
    ref = next(iter(results.values())).trace.window((n - 1) * T, n * T)
    ax2.plot(ref["t"] - (n - 1) * T, ref["omega_ref"], "--", color="0.6", lw=0.8)
    ax2.set_ylabel("omega_ref [rps] (dashed)")
    ax.set_xlabel(f"t in cycle {n - 1} [s]")
    ax.set_ylabel("error omega_ref - omega [rps]")
    ax.set_title(
        f"error over one cycle: {title}" + (" (PID clipped)" if "pid" in results and others else ""),
        fontsize=9 if o else None,
    )
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    p1 = folder / f"{stem}_error.png"
    fig.savefig(p1, dpi=90)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(9, 4))
    for label, r in results.items():
        ax.plot(np.arange(r.cycle_rms_rps.size), r.cycle_rms_rps, "o-", ms=3, label=label)
    if doc["task"] == "payload-step":
        ax.axvline(make_task("payload-step").payload_step_cycle - 0.5, color="k", lw=0.8, ls=":")
    ax.set_yscale("log")
    ax.yaxis.set_major_formatter("{x:g}")
    ax.yaxis.set_minor_formatter("{x:g}")
    ax.xaxis.get_major_locator().set_params(integer=True)
    ax.set_xlabel("cycle")
    ax.set_ylabel("RMS error [rps]")
    ax.set_title(f"RMS per cycle: {title}", fontsize=9 if o else None)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    fig.tight_layout()
    p2 = folder / f"{stem}_rms.png"
    fig.savefig(p2, dpi=90)
    plt.close(fig)
    return [p1, p2]
