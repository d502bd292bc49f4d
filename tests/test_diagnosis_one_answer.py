"""One answer everywhere: on a recording of the many-effect ``lab-rig``, the verdict, the found
effects' table, "Apply found effects" (one rig patch), "Compensate" (nfl_informed's
feed-forward) and the closed-loop check all name the same effects with the same parameters."""

from __future__ import annotations

import html

import pytest

from stribeck.core.diagnosis.pipeline import diagnose
from stribeck.core.experiments.informed import FEED_FORWARD, informed_from_diagnosis
from stribeck.core.recording.record import record
from stribeck.core.standin.scenarios import build_standin, load_scenario
from stribeck.web.tabs.diagnose_view import found_effects, found_html

pytestmark = pytest.mark.slow  # the lab-rig diagnosis they share takes 16 s


@pytest.fixture(scope="module")
def lab_rig_doc() -> dict:
    return diagnose(record("gap-probe", build_standin("lab-rig", (), seed=1), seed=1)).to_json()


def test_many_effects_are_found_and_nothing_false(lab_rig_doc):
    doc, truth = lab_rig_doc, {e.name for e in load_scenario("lab-rig")}
    assert len(doc["found"]) >= 5 and set(doc["found"]) <= truth, doc["found"]
    assert not doc["outside_catalogue"], doc["verdict"]
    assert doc["verdict"]["text"].startswith("explained by " + " + ".join(doc["found"]))
    assert doc["limits"] == []


def test_the_verdict_the_table_apply_and_compensate_agree(lab_rig_doc):
    doc = lab_rig_doc
    names = doc["found"]
    assert [e["name"] for e in doc["found_effects"]] == names
    patch = found_effects(doc)
    assert list(patch) == names  # every lab-rig effect is one the stand-in has
    assert patch == doc["closed_loop"]["effects"]  # the closed loop re-simulated the same rig
    inf = informed_from_diagnosis(doc)
    assert set(inf.effects) == {n for n in names if n in FEED_FORWARD}
    assert set(inf.ignored) == {n for n in names if n not in FEED_FORWARD}
    fitted = {e["name"]: e["params"] for e in doc["found_effects"]}
    assert all(inf.effects[n] == fitted[n] for n in inf.effects)
    table = found_html(doc)
    assert all(n in table for n in names)
    assert all(html.escape(f"{n}: {why}") in table for n, why in inf.not_compensated().items())
