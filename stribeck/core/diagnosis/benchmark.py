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


def _tracking_draw(name: str, rng: np.random.Generator):
    e = CATALOGUE[name].draw(rng)
    if name == "position_friction" and e.shape == "bump":
        e = replace(e, center_m=float(rng.uniform(*TRACKING_BUMP_CENTRE_M)))
    return e


def plan(seed: int, cases: int, outside: bool = True, probe: str = "gap-probe") -> list[dict]:
    """The cases: ``cases`` draws of each effect, ``cases`` nulls, the pairs and the tracking runs,
    and (``outside``) ``cases`` draws of each test-only effect outside the catalogue, recorded
    with ``probe`` (``gap-probe`` or ``gap-probe-slow``); with the plain probe also ``cases``
    null slow probes, whose refit's F_S and omega_s the benchmark checks. The outside and slow
    cases come from generators of their own, so that the other cases stay what they were for a
    seed."""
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
    return out


def _ratio(a, b):
    return None if a is None or not b else float(a / b)


def run_case(case: dict) -> dict:
    sd = build_standin(None, tuple(case["effects"]), seed=case["seed"])
    tr = record(case["protocol"], sd, seed=case["seed"])  # no labels: the diagnosis is not told
    t0 = time.perf_counter()
    doc = diagnose(tr, closed_loop=False).to_json()
    elapsed = time.perf_counter() - t0
    by_name = {e["name"]: e for e in doc["effects"]}
    truth = [e.name for e in case["effects"]]
    return {
        "kind": case["kind"],
        "protocol": case["protocol"],
        "truth": truth,
        "params": {e.name: e.params() for e in case["effects"]},
        "seed": case["seed"],
        "top_effect": doc["top_effect"],
        "found": doc["found"],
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
        "median_elapsed_s": float(np.median([r["elapsed_s"] for r in results])),
        "targets": TARGETS,
    }


def gap_benchmark(seed: int = 1, cases: int = 2, progress: bool = True, probe: str = "gap-probe") -> dict:
    import torch

    torch.set_num_threads(1)  # many small fits: threads only contend
    todo = plan(seed, cases, probe=probe)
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


def format_benchmark(d: dict) -> str:
    labels = list(d["confusion"])
    short = {n: n[:6] for n in labels}
    lines = [
        f"gap-benchmark, seed {d['seed']} (thresholds set on seed {d['tuning_seed']}), {len(d['cases'])} cases:",
        f"  top-1 accuracy, single effects   {d['top1_accuracy']:.3f}   (target >= 0.95)",
        f"  false positives on null cases    {d['null_false_positive_rate']:.3f}   (target 0)",
        f"  median held-out shrink           {d['median_heldout_shrink']:.3f}   (target >= 0.80)",
        f"  pairs with both in the top two   {d['pair_top2_rate']:.3f}   (target >= 0.80)",
        f"  median diagnosis time            {d['median_elapsed_s']:.1f} s",
    ]
    if d.get("outside_catalogue_recall") is not None:
        lines += [
            f"  outside the catalogue, recall    {d['outside_catalogue_recall']:.3f}   (target >= 0.90)",
            f"  ... remainder names its variable {d['remainder_variable_rate']:.3f}",
        ]
    lines += [
        f"  false outside_catalogue, catalogue cases {d['false_outside_catalogue_rate']:.3f}   (target <= 0.05)",
        f"  outside_catalogue on null cases  {d['null_outside_catalogue_rate']:.3f}   (target 0)",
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
        elif c["kind"] != "outside" and c.get("outside_catalogue"):
            lines.append(f"  false outside: {c['truth'] or 'null'} ({c['protocol']}) -> {c['verdict']}")
    return "\n".join(lines)
