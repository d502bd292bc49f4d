"""``stribeck gap-benchmark``: the diagnosis on recordings whose effect it is not told.

Stand-in gap probes (and some plain tracking runs) for the null case, for each catalogue
effect alone at random magnitudes within the datasheet's ranges, and for a few pairs, each
with logger noise and a unit spread drawn from its seed (a friction bump on a tracking run is
centred in the part of the stroke tracking visits). The diagnosis sees only the recording
(metadata: source and protocol). The diagnosis' thresholds were set on seed
TUNING_SEED; report on other seeds.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
from tqdm import tqdm

from stribeck.core.diagnosis.pipeline import diagnose
from stribeck.core.names import GAP_CASE_KINDS
from stribeck.core.proc import one_math_thread
from stribeck.core.recording.record import record
from stribeck.core.standin.effects import CATALOGUE
from stribeck.core.standin.outside import OUTSIDE
from stribeck.core.standin.scenarios import build_standin

TUNING_SEED = 1000
TARGETS = {
    "top1_accuracy": 0.95,
    "null_false_positive_rate": 0.0,
    "median_heldout_shrink": 0.80,
    "pair_top2_rate": 0.80,
    "outside_catalogue_recall": 0.90,
    "false_outside_catalogue_rate": 0.05,
    "slow_probe_nominal_error": 0.05,
    "many_recall": 0.85,
    "many_precision": 0.90,
    "many_median_explained_share": 0.80,
    "mixed_known_found_rate": 0.90,
    "mixed_outside_flagged_rate": 0.90,
    "lab_rig_min_found": 6,
    "every_effect_min_found": 8,
}
NOMINAL_KEYS = ("F_S_A", "F_C_A", "omega_s_rps", "F_v_A_per_rps")
"""the refit's parameters whose error against the unit's own curve a null case reports"""
PAIRS = (
    ("cogging", "payload"),
    ("position_friction", "current_lag"),
    ("direction_asymmetry", "string_compliance"),
    ("thermal_drift", "cogging"),
    ("dynamic_friction", "time_delay"),
    ("velocity_sensing", "position_friction"),
    ("backlash", "thermal_drift"),
    ("string_compliance", "cogging"),
    ("payload", "direction_asymmetry"),
    ("current_lag", "thermal_drift"),
)
"""two-effect combinations a rig can hold; ``--cases N`` records the first 2N (all from N = 4 on),
so the pairs of ``--cases 1-3`` are what they were before the list grew"""
TRACKING_EFFECTS = ("cogging", "position_friction", "payload", "dynamic_friction", "current_lag", "thermal_drift")
"""effects recorded under the tracking protocol too (the PID with the simulation gains; with
the two-mass effects, velocity sensing or a delay it chatters at the loop's Nyquist rate)"""
TRACKING_BUMP_CENTRE_M = (0.01, 0.04)
"""a friction bump on a tracking run is centred here [m]: tracking visits 0-5 cm of the stroke
(the datasheet's 1-11 cm is the part the gap probe visits); elsewhere the recording would not
hold the effect at all"""
MANY_SIZE = (3, 7)
"""catalogue effects in a ``many`` case, drawn per case (a rig holds them all at once: the
every-effect scenario holds the eleven)"""
MANY_PER_CASES = 5
"""``many`` cases per ``--cases`` (20 at ``--cases 4``)"""
MIXED_PER_CASES = 3
"""``mixed`` cases per ``--cases``: one catalogue effect beside one test-only effect"""
SCENARIOS = ("lab-rig", "every-effect")
"""the shipped many-effect scenarios, each recorded on SCENARIO_SEEDS unit seeds"""
SCENARIO_SEEDS = 5
"""seeds of each scenario (one at ``--cases 1``)"""


def _tracking_draw(name: str, rng: np.random.Generator):
    e = CATALOGUE[name].draw(rng)
    if name == "position_friction" and e.shape == "bump":
        e = replace(e, center_m=float(rng.uniform(*TRACKING_BUMP_CENTRE_M)))
    return e


def plan(seed: int, cases: int, outside: bool = True, probe: str = "gap-probe", kinds=GAP_CASE_KINDS) -> list[dict]:
    """The cases: ``cases`` draws of each effect, ``cases`` nulls, the pairs and the tracking runs,
    and (``outside``) ``cases`` draws of each test-only effect outside the catalogue, recorded
    with ``probe`` (``gap-probe`` or ``gap-probe-slow``); with the plain probe also ``cases``
    null slow probes, whose refit's F_S and omega_s the benchmark checks; then the many-effect
    kinds (:func:`_many_cases`). Only the case kinds in ``kinds``. The outside, slow and
    many-effect cases come from generators of their own, so that the other cases stay what they
    were for a seed."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(cases):
        out.append({"kind": "null", "protocol": probe, "effects": [], "seed": int(rng.integers(2**31))})
        for name, cls in CATALOGUE.items():
            out.append({"kind": "single", "protocol": probe, "effects": [cls.draw(rng)], "truth": name,
                        "seed": int(rng.integers(2**31))})  # fmt: skip
    for a, b in PAIRS[: max(1, cases * 2) if cases < 4 else None]:
        pair = [CATALOGUE[a].draw(rng), CATALOGUE[b].draw(rng)]
        out.append({"kind": "pair", "protocol": probe, "effects": pair, "seed": int(rng.integers(2**31))})
    out.append({"kind": "null", "protocol": "tracking", "effects": [], "seed": int(rng.integers(2**31))})
    for name in TRACKING_EFFECTS[: max(2, cases * 2)]:
        out.append({"kind": "single", "protocol": "tracking", "effects": [_tracking_draw(name, rng)], "truth": name,
                    "seed": int(rng.integers(2**31))})  # fmt: skip
    if outside:
        rng_out = np.random.default_rng([seed, 16])
        for _ in range(cases):
            for name, cls in OUTSIDE.items():
                out.append({"kind": "outside", "protocol": probe, "effects": [cls.draw(rng_out)],
                            "truth": name, "seed": int(rng_out.integers(2**31))})  # fmt: skip
    if probe == "gap-probe":
        rng_slow = np.random.default_rng([seed, 3])
        for _ in range(cases):
            seed_slow = int(rng_slow.integers(2**31))
            out.append({"kind": "null", "protocol": "gap-probe-slow", "effects": [], "seed": seed_slow})
    out += _many_cases(seed, cases, probe)
    return [c for c in out if c["kind"] in kinds]


def _many_cases(seed: int, cases: int, probe: str) -> list[dict]:
    """``many``: MANY_SIZE catalogue effects at once; ``mixed``: one beside a test-only effect;
    ``scenario``: the shipped scenarios on their seeds. Generators of their own, as the outside cases'."""
    rng = np.random.default_rng([seed, 32])
    out = []
    for _ in range(MANY_PER_CASES * cases):
        names = rng.choice(list(CATALOGUE), size=int(rng.integers(MANY_SIZE[0], MANY_SIZE[1] + 1)), replace=False)
        out.append({"kind": "many", "protocol": probe, "effects": [CATALOGUE[n].draw(rng) for n in names],
                    "seed": int(rng.integers(2**31))})  # fmt: skip
    for _ in range(MIXED_PER_CASES * cases):
        known = CATALOGUE[str(rng.choice(list(CATALOGUE)))].draw(rng)
        unknown = OUTSIDE[str(rng.choice(list(OUTSIDE)))].draw(rng)
        out.append({"kind": "mixed", "protocol": probe, "effects": [known, unknown],
                    "seed": int(rng.integers(2**31))})  # fmt: skip
    for name in SCENARIOS:
        for _ in range(SCENARIO_SEEDS if cases > 1 else 1):
            out.append({"kind": "scenario", "scenario": name, "protocol": probe, "effects": [],
                        "seed": int(rng.integers(2**31))})  # fmt: skip
    return out


def _ratio(a, b):
    return None if a is None or not b else float(a / b)


def run_case(case: dict) -> dict:
    sd = build_standin(case.get("scenario"), tuple(case["effects"]), seed=case["seed"])
    tr = record(case["protocol"], sd, seed=case["seed"])  # no labels: the diagnosis is not told
    t0 = time.perf_counter()
    doc = diagnose(tr, closed_loop=False).to_json()
    elapsed = time.perf_counter() - t0
    by_name = {e["name"]: e for e in doc["effects"]}
    truth = [e.name for e in case["effects"]] if case["effects"] else [e.name for e in sd.effects]
    return {
        "kind": case["kind"],
        "scenario": case.get("scenario"),
        "protocol": case["protocol"],
        "truth": truth,
        "params": {e.name: e.params() for e in sd.effects},
        "seed": case["seed"],
        "top_effect": doc["top_effect"],
        "found": doc["found"],
        "alike": {g["found"]: [m["name"] for m in g["alike"]] for g in doc["inseparable"]},
        "heldout_shrink": {n: by_name[n]["heldout_shrink"] for n in truth if n in by_name},
        "unexplained": doc["gap"]["unexplained"],
        "outside_catalogue": doc["outside_catalogue"],
        "explained_share": doc["explained_share"],
        "remaining_share": 1.0 - doc["explained_share"],
        "implausible_refit": doc["plausibility"]["implausible"],
        "remainder_variable": doc["remainder"]["variable"],
        # where each case sits against the verdict's thresholds (how they were chosen)
        "after_over_floor": _ratio(doc["gap"]["after"], doc["gap"].get("null_floor")),
        "held_over_free": _ratio(doc["plausibility"]["gap_held"], doc["plausibility"]["gap_free"]),
        "verdict": doc["verdict"]["text"],
        # the refit against the unit's own curve: relative error of each parameter
        "nominal_error": {k: doc["nominal"]["refit"][k] / getattr(sd.friction, k) - 1.0 for k in NOMINAL_KEYS},
        "elapsed_s": elapsed,
    }


def _margins(results: list[dict]) -> dict:
    """By case kind: the range of the remaining share, of the remaining gap over the null floor
    and of the held refit's gap over the free one's (the verdict's thresholds: 0.5, 3, 2)."""
    out = {}
    for kind in ("null", "single", "pair", "outside"):
        rs = [r for r in results if r["kind"] == kind]
        row = {}
        for key in ("remaining_share", "after_over_floor", "held_over_free"):
            v = [r.get(key) for r in rs]
            v = [x for x in v if x is not None]
            row[key] = [float(min(v)), float(max(v))] if v else None
        out[kind] = row
    return out


def _nominal_errors(nulls: list[dict]) -> dict:
    """By protocol: the largest |relative error| of each refit parameter over the null cases."""
    out: dict = {}
    for r in nulls:
        if "nominal_error" in r:
            row = out.setdefault(r["protocol"], {})
            for k, v in r["nominal_error"].items():
                row[k] = max(row.get(k, 0.0), abs(v))
    return out


def _case_counts(r: dict) -> dict:
    """A case's known effects against those found: hits, misses and false finds; ``named``: the
    hits and the known effects the diagnosis said it cannot tell from a found one."""
    known = [n for n in r["truth"] if n in CATALOGUE]
    found = r["found"] or []
    alike = {m for ms in (r.get("alike") or {}).values() for m in ms}
    named = set(known) & (set(found) | alike)
    return {"known": len(known), "hits": len(set(known) & set(found)), "false": len(set(found) - set(known)),
            "named": len(named)}  # fmt: skip


def _verdict_right(r: dict) -> bool:
    """The verdict reads "explained by ..." when every effect is in the catalogue, "explained in
    part by ..." beside one that is not."""
    return r["verdict"].startswith("explained in part by" if r["kind"] == "mixed" else "explained by")


def _many_summary(results: list[dict]) -> dict:
    """By case kind (and scenario): effect recall and precision over all its cases, the median
    explained share and how often the verdict is right."""
    out = {}
    groups: dict[str, list] = {}
    for r in results:
        if r["kind"] in ("many", "mixed", "scenario"):
            groups.setdefault(r["kind"] if r["kind"] != "scenario" else r["scenario"], []).append(r)
    for key, rs in groups.items():
        c = [_case_counts(r) for r in rs]
        hits, known, false = (sum(x[k] for x in c) for k in ("hits", "known", "false"))
        out[key] = {
            "cases": len(rs),
            "recall": hits / known if known else None,
            "recall_with_alike": sum(x["named"] for x in c) / known if known else None,
            "precision": hits / (hits + false) if hits + false else None,
            "median_explained_share": float(np.median([r["explained_share"] for r in rs])),
            "verdict_right_rate": float(np.mean([_verdict_right(r) for r in rs])),
            "found_of_known": [f"{x['hits']}/{x['known']}" for x in c],
            "named_of_known": [f"{x['named']}/{x['known']}" for x in c],
            "min_found": min(x["hits"] for x in c),
            "median_elapsed_s": float(np.median([r["elapsed_s"] for r in rs])),
            "false_finds": false,
            "flagged_outside": int(sum(bool(r["outside_catalogue"]) for r in rs)),
        }
        if key == "mixed":
            out[key]["known_found_rate"] = float(np.mean([x["hits"] == x["known"] for x in c]))
            out[key]["outside_flagged_rate"] = float(np.mean([bool(r["outside_catalogue"]) for r in rs]))
    return out


def summarize(results: list[dict]) -> dict:
    singles = [r for r in results if r["kind"] == "single"]
    nulls = [r for r in results if r["kind"] == "null"]
    pairs = [r for r in results if r["kind"] == "pair"]
    outside = [r for r in results if r["kind"] == "outside"]
    catalogue = singles + pairs
    labels = ["none", *CATALOGUE]
    confusion = {t: {p: 0 for p in labels} for t in labels}
    for r in singles + nulls:
        t = r["truth"][0] if r["truth"] else "none"
        confusion[t][r["top_effect"] or "none"] += 1
    shrinks = [r["heldout_shrink"].get(r["truth"][0]) for r in singles]
    shrinks = [s for s in shrinks if s is not None]
    errors = _nominal_errors(nulls)
    slow = errors.get("gap-probe-slow")
    return {
        "top1_accuracy": float(np.mean([r["top_effect"] == r["truth"][0] for r in singles])) if singles else None,
        "null_false_positive_rate": float(np.mean([r["top_effect"] is not None for r in nulls])) if nulls else None,
        "median_heldout_shrink": float(np.median(shrinks)) if shrinks else None,
        "pair_top2_rate": float(np.mean([set(r["truth"]) <= set(r["found"][:2]) for r in pairs])) if pairs else None,
        "outside_catalogue_recall": (float(np.mean([r["outside_catalogue"] for r in outside])) if outside else None),
        "remainder_variable_rate": (
            float(np.mean([r["remainder_variable"] == OUTSIDE[r["truth"][0]].variable for r in outside]))
            if outside
            else None
        ),
        "false_outside_catalogue_rate": (
            float(np.mean([r["outside_catalogue"] for r in catalogue])) if catalogue else None
        ),
        "null_outside_catalogue_rate": float(np.mean([r["outside_catalogue"] for r in nulls])) if nulls else None,
        "nominal_error_on_nulls": errors,
        "slow_probe_nominal_error": max(slow["F_S_A"], slow["omega_s_rps"]) if slow else None,
        "threshold_margins": _margins(results),
        "confusion": confusion,
        "many_effects": _many_summary(results),
        "median_elapsed_s": float(np.median([r["elapsed_s"] for r in results])),
        "targets": TARGETS,
    }


def gap_benchmark(
    seed: int = 1, cases: int = 2, progress: bool = True, probe: str = "gap-probe", kinds=GAP_CASE_KINDS
) -> dict:
    one_math_thread()  # many small fits: threads only contend
    todo = plan(seed, cases, probe=probe, kinds=kinds)
    results = []
    for case in tqdm(todo, desc="gap-benchmark", unit="case", disable=not progress):
        results.append(run_case(case))
    out = summarize(results)
    out["seed"], out["tuning_seed"], out["cases"] = seed, TUNING_SEED, results
    return out


def _nominal_lines(d: dict) -> list[str]:
    lines = []
    for protocol, row in (d.get("nominal_error_on_nulls") or {}).items():
        txt = ", ".join(f"{'_'.join(k.split('_')[:2])} {100 * v:.2f} %" for k, v in row.items())
        lines.append(f"  null refit, largest error ({protocol}): {txt}")
    if d.get("slow_probe_nominal_error") is not None:
        worst = 100 * d["slow_probe_nominal_error"]
        lines.append(f"  ... F_S and omega_s on slow probes {worst:.2f} %   (target <= 5 %)")
    return lines


def _num(v, spec: str = ".3f") -> str:
    return "-" if v is None else format(v, spec)


def _many_lines(d: dict) -> list[str]:
    """The many-effect kinds: recall, precision, explained share and verdicts, by kind."""
    t = d.get("targets") or TARGETS
    goals = {
        "many": f"recall >= {t['many_recall']}, precision >= {t['many_precision']},"
        f" explained >= {t['many_median_explained_share']}",
        "mixed": f"known found >= {t['mixed_known_found_rate']}, outside flagged >= {t['mixed_outside_flagged_rate']}",
        "lab-rig": f">= {t['lab_rig_min_found']} found on every seed, nothing false, not outside",
        "every-effect": f">= {t['every_effect_min_found']} found",
    }
    lines = []
    for key, g in (d.get("many_effects") or {}).items():
        lines.append(
            f"  {key:13s} {g['cases']:3d} cases: recall {_num(g['recall'])}, precision {_num(g['precision'])},"
            f" explained {_num(g['median_explained_share'])}, verdict right {_num(g['verdict_right_rate'])},"
            f" outside {g['flagged_outside']}, median {g['median_elapsed_s']:.1f} s   (target {goals.get(key, '-')})"
        )
        if key == "mixed":
            rates = _num(g["known_found_rate"]), _num(g["outside_flagged_rate"])
            lines.append(f"    known found {rates[0]}, outside flagged {rates[1]}")
        else:
            lines.append(f"    found of known: {' '.join(g['found_of_known'])}; false finds {g['false_finds']}")
            if g.get("named_of_known") and g["named_of_known"] != g["found_of_known"]:
                lines.append(
                    f"    with those not told apart from a found one: {' '.join(g['named_of_known'])}"
                    f" (recall {_num(g.get('recall_with_alike'))})"
                )
    return lines


def format_benchmark(d: dict) -> str:
    labels = list(d["confusion"])
    short = {n: n[:6] for n in labels}
    lines = [
        f"gap-benchmark, seed {d['seed']} (thresholds set on seed {d['tuning_seed']}), {len(d['cases'])} cases:",
        f"  top-1 accuracy, single effects   {_num(d['top1_accuracy'])}   (target >= 0.95)",
        f"  false positives on null cases    {_num(d['null_false_positive_rate'])}   (target 0)",
        f"  median held-out shrink           {_num(d['median_heldout_shrink'])}   (target >= 0.80)",
        f"  pairs with both in the top two   {_num(d['pair_top2_rate'])}   (target >= 0.80)",
        f"  median diagnosis time            {d['median_elapsed_s']:.1f} s",
        *_many_lines(d),
    ]
    if d.get("outside_catalogue_recall") is not None:
        lines += [
            f"  outside the catalogue, recall    {d['outside_catalogue_recall']:.3f}   (target >= 0.90)",
            f"  ... remainder names its variable {d['remainder_variable_rate']:.3f}",
        ]
    lines += [
        f"  false outside_catalogue, catalogue cases {_num(d['false_outside_catalogue_rate'])}   (target <= 0.05)",
        f"  outside_catalogue on null cases  {_num(d['null_outside_catalogue_rate'])}   (target 0)",
        *_nominal_lines(d),
        "confusion (rows: the effect recorded, columns: the top effect found):",
        " " * 20 + " ".join(f"{short[p]:>6s}" for p in labels),
    ]
    for t in labels:
        row = d["confusion"][t]
        if sum(row.values()):
            lines.append(f"{t:20s}" + " ".join(f"{row[p]:6d}" for p in labels))
    wrong = [c for c in d["cases"] if c["kind"] == "single" and c["top_effect"] != c["truth"][0]]
    for c in wrong[:10]:
        lines.append(f"  missed: {c['truth'][0]} {c['params']} ({c['protocol']}) -> {c['top_effect']}")
    for kind, row in (d.get("threshold_margins") or {}).items():
        if any(row.values()):
            txt = ", ".join(f"{k} {v[0]:.3g}-{v[1]:.3g}" for k, v in row.items() if v)
            lines.append(f"  {kind:8s} {txt}")
    for c in d["cases"]:
        named = c["kind"] == "outside" and c["remainder_variable"] == OUTSIDE[c["truth"][0]].variable
        if c["kind"] == "outside" and not (c["outside_catalogue"] and named):
            lines.append(f"  outside missed: {c['truth'][0]} {c['params']} -> {c['verdict']}")
        elif c["kind"] not in ("outside", "mixed") and c.get("outside_catalogue"):
            lines.append(f"  false outside: {c['truth'] or 'null'} ({c['protocol']}) -> {c['verdict']}")
    return "\n".join(lines)
