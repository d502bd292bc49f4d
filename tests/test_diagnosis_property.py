"""Whatever the rig can record, the diagnosis gives a verdict: drawn scenarios, effect sets,
parameters at the edges of their ranges and seeds. ``STRIBECK_PROPERTY_EXAMPLES`` sets how many
(the benchmark runs 200; CI a few, each a recording and a whole diagnosis)."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from stribeck.core.diagnosis.data import moving_mask, prepare
from stribeck.core.diagnosis.pipeline import diagnose
from stribeck.core.errors import DataError, ParameterError
from stribeck.core.recording.record import record
from stribeck.core.standin.effects import CATALOGUE
from stribeck.core.standin.scenarios import build_standin, scenario_names

EXAMPLES = int(os.environ.get("STRIBECK_PROPERTY_EXAMPLES", "2"))


@st.composite
def effect(draw, name: str):
    """One catalogue effect, each parameter at an edge of its visible range or of what the model accepts."""
    cls = CATALOGUE[name]
    kw = {}
    for k, (lo, hi) in cls.RANGES.items():
        edges = [lo, hi, *(v for v in cls.LIMITS.get(k, ()) if math.isfinite(v))]
        v = draw(st.sampled_from(edges))
        kw[k] = int(v) if k in cls.INTEGER else float(v)
    for k, choices in cls.CHOICES.items():
        kw[k] = draw(st.sampled_from(choices))
    return cls(**kw)


@st.composite
def rig(draw):
    """(scenario or None, extra effects, seed)."""
    scenario = draw(st.sampled_from([None, *scenario_names()]))
    names = draw(st.lists(st.sampled_from(sorted(CATALOGUE)), max_size=4, unique=True))
    return scenario, tuple(draw(effect(n)) for n in names), draw(st.integers(0, 10_000))


@pytest.mark.slow
@pytest.mark.timeout(120 + 60 * EXAMPLES)  # a recording and a whole diagnosis each
@settings(max_examples=EXAMPLES, deadline=None, derandomize=EXAMPLES < 20, suppress_health_check=list(HealthCheck))
@given(rig())
def test_every_recording_the_rig_makes_gets_a_verdict(drawn):
    scenario, effects, seed = drawn
    try:
        unit = build_standin(scenario, effects, seed=seed)
        tr = record("gap-probe", unit, seed=seed)
    except ParameterError:
        return  # not a rig: the stand-in refuses it, so nothing is recorded
    try:
        doc = diagnose(tr).to_json()
    except DataError as exc:  # the one refusal: a rig that hardly moved says nothing of its friction
        rec = prepare(tr)
        moving = int(np.count_nonzero(rec.fit & moving_mask(rec.omega, rec.rate_hz, guard=0)))
        assert "moving samples to re-identify" in str(exc) and moving < 50, (str(exc), moving)
        return
    print(scenario, [e.name for e in effects], seed, "->", doc["found"], doc["limits"], flush=True)  # with -s
    assert doc["verdict"]["text"], doc["verdict"]
    assert isinstance(doc["limits"], list)
    for lim in doc["limits"]:
        assert set(lim) == {"step", "reason", "consequence"} and lim["reason"], lim
