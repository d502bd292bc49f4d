"""Effects a recording cannot tell apart are named beside the found one, not dropped."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from stribeck.core.diagnosis.groups import ALIKE_R, ALIKE_SHRINK, alike
from stribeck.core.diagnosis.pipeline import diagnose
from stribeck.core.diagnosis.report import _sections, format_diagnosis
from stribeck.core.recording.record import record
from stribeck.core.standin.scenarios import build_standin
from stribeck.web.tabs.diagnose_view import missing_md


def _ranking(base_u, corrections: dict[str, tuple[np.ndarray, float]]):
    scored = [(SimpleNamespace(name=n, u_hat=base_u + c), {}, shrink) for n, (c, shrink) in corrections.items()]
    return SimpleNamespace(scored=scored)


def test_only_a_candidate_that_follows_a_found_one_and_closes_enough_alone_is_alike():
    t = np.linspace(0.0, 10.0, 5000)
    rec = SimpleNamespace(moving=np.ones(t.size, bool))
    base = SimpleNamespace(u_nominal=np.zeros(t.size))
    lag = np.sin(7 * t)
    ranking = _ranking(base.u_nominal, {
        "current_lag": (lag, 0.5),
        "time_delay": (lag + 0.1 * np.sin(40 * t), 0.3),  # follows the lag: r about 0.99
        "payload": (lag + 1.0 * np.cos(3 * t), 0.3),  # half its own: r about 0.7
        "velocity_sensing": (lag, ALIKE_SHRINK / 2),  # the lag's shape, but closes too little alone
    })  # fmt: skip
    groups = alike(rec, base, ranking, ["current_lag"])
    assert [g["found"] for g in groups] == ["current_lag"]
    assert [m["name"] for m in groups[0]["alike"]] == ["time_delay"]
    assert groups[0]["alike"][0]["r"] >= ALIKE_R and "time_delay" in groups[0]["reason"]
    assert alike(rec, base, ranking, ["payload"]) == []  # nothing follows the payload closely


@pytest.mark.slow
def test_the_every_effect_probe_says_which_effects_it_cannot_tell_apart():
    """On the every-effect rig the probe's gap is one inertia-like signature and a lag's: a
    payload, a string's stretch and a gear play each close all of it alone, a delay what the lag
    closes. The diagnosis keeps one of each and names the others beside it, in the JSON, the
    verdict, the report and the Diagnose tab."""
    sd = build_standin("every-effect", (), seed=1)
    doc = diagnose(record("gap-probe", sd, seed=1), closed_loop=False).to_json()
    truth = {e.name for e in sd.effects}
    groups = {g["found"]: {m["name"] for m in g["alike"]} for g in doc["inseparable"]}
    assert set(groups) <= set(doc["found"]) and all(m <= truth - set(doc["found"]) for m in groups.values())
    together = [{f, *m} for f, m in groups.items()]
    assert any({"payload", "backlash", "string_compliance"} <= g for g in together), groups
    assert any({"current_lag", "time_delay"} <= g for g in together), groups
    assert "not told apart on this recording" in doc["verdict"]["text"]
    for g in doc["inseparable"]:
        assert all(m["r"] >= ALIKE_R and m["heldout_shrink"] >= ALIKE_SHRINK for m in g["alike"])
        assert g["reason"] in format_diagnosis(doc) and g["reason"] in missing_md(doc)
    table = dict(_sections(doc))["Not told apart on this recording"]  # the HTML report's
    assert all(f"<td>{m}</td>" in table for m in set().union(*groups.values()))
