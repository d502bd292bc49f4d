"""The gap benchmark's many-effect kinds: what ``plan`` draws and how ``summarize`` counts them."""

from __future__ import annotations

import pytest

from stribeck.core.diagnosis.benchmark import MANY_SIZE, format_benchmark, plan, summarize
from stribeck.core.standin.effects import CATALOGUE
from stribeck.core.standin.outside import OUTSIDE


def test_cases_4_draws_the_many_effect_kinds_the_issue_asks_for():
    cases = plan(seed=7, cases=4, kinds=("many", "mixed", "scenario"))
    many = [c for c in cases if c["kind"] == "many"]
    mixed = [c for c in cases if c["kind"] == "mixed"]
    assert len(many) >= 20 and len(mixed) >= 10
    for c in many:
        names = [e.name for e in c["effects"]]
        assert MANY_SIZE[0] <= len(names) <= MANY_SIZE[1] and len(set(names)) == len(names)
        assert set(names) <= set(CATALOGUE)
    for c in mixed:
        known, unknown = (e.name for e in c["effects"])
        assert known in CATALOGUE and unknown in OUTSIDE
    scen = [c["scenario"] for c in cases if c["kind"] == "scenario"]
    assert scen.count("lab-rig") == 5 and scen.count("every-effect") == 5
    # the earlier kinds are what they were for a seed (81 cases, as drawn before these kinds came):
    # the new ones come from generators of their own
    old = plan(seed=7, cases=4, kinds=("null", "single", "pair", "outside"))
    assert len(old) == 81 and [c["seed"] for c in old[:3]] == [2029167941, 1342382292, 1073283950]
    assert old[-1]["seed"] == 1899593677


def _result(kind, truth, found, verdict, share=0.9, outside=False, scenario=None):
    top = found[0] if found else None
    return {"kind": kind, "scenario": scenario, "protocol": "gap-probe", "truth": truth, "found": found,
            "top_effect": top, "verdict": verdict, "explained_share": share, "outside_catalogue": outside,
            "heldout_shrink": {}, "elapsed_s": 10.0, "remainder_variable": None}  # fmt: skip


def test_recall_precision_and_verdicts_are_counted_per_kind():
    results = [
        _result("many", ["cogging", "payload", "backlash"], ["cogging", "payload"], "explained by cogging + payload"),
        _result("many", ["cogging", "time_delay"], ["cogging", "time_delay", "current_lag"], "explained by ..."),
        _result("mixed", ["cogging", "quadratic_drag"], ["cogging"], "explained in part by cogging (40%)", 0.4, True),
        _result("mixed", ["payload", "stroke_force"], [], "not in the catalogue: ...", 0.0, True),
        _result("scenario", ["cogging", "payload"], ["cogging"], "explained by cogging", scenario="lab-rig"),
    ]
    s = summarize(results)["many_effects"]
    assert s["many"]["recall"] == pytest.approx(4 / 5)  # two of three, two of two
    assert s["many"]["precision"] == pytest.approx(4 / 5)  # one false find of five
    assert s["many"]["verdict_right_rate"] == 1.0 and s["many"]["found_of_known"] == ["2/3", "2/2"]
    assert s["mixed"]["known_found_rate"] == 0.5 and s["mixed"]["outside_flagged_rate"] == 1.0
    assert s["mixed"]["verdict_right_rate"] == 0.5  # "not in the catalogue" lost the known effect
    assert s["lab-rig"]["min_found"] == 1 and s["lab-rig"]["recall"] == 0.5
    d = {**summarize(results), "seed": 7, "tuning_seed": 1000, "cases": results}
    text = format_benchmark(d)  # a run of these kinds alone prints; the missing kinds' figures are "-"
    assert "top-1 accuracy, single effects   -" in text
    assert "many            2 cases: recall 0.800, precision 0.800" in text, text
    assert "known found 0.500, outside flagged 1.000" in text


def test_effects_said_to_be_alike_a_found_one_count_as_named_not_found():
    """Recall stays the found effects'; the named recall adds those the diagnosis said it cannot
    tell from a found one, and only the true ones among them."""
    r = _result(
        "scenario", ["payload", "backlash", "cogging"], ["payload"], "explained by payload", scenario="every-effect"
    )
    r["alike"] = {"payload": ["backlash", "string_compliance"]}  # string_compliance is not on this rig
    s = summarize([r])["many_effects"]["every-effect"]
    assert s["recall"] == pytest.approx(1 / 3) and s["recall_with_alike"] == pytest.approx(2 / 3)
    assert s["found_of_known"] == ["1/3"] and s["named_of_known"] == ["2/3"]
    text = format_benchmark({**summarize([r]), "seed": 7, "tuning_seed": 1000, "cases": [r]})
    assert "with those not told apart from a found one: 2/3 (recall 0.667)" in text, text


def test_kinds_on_the_command_line_are_checked(capsys):
    from stribeck.cli import build_parser

    assert build_parser().parse_args(["gap-benchmark", "--kinds", "many, mixed"]).kinds == ("many", "mixed")
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(["gap-benchmark", "--kinds", "many,lots"])
    assert exc.value.code == 2 and "unknown kinds ['lots']" in capsys.readouterr().err
