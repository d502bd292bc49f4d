"""Diagnosis beyond the catalogue: the stand-in's test-only effects, the verdict's
plausibility check of the refit, the remainder's sparse fit, and the rule that keeps an
effect that grows the common gap out of ``found``."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from stribeck.core.diagnosis.data import prepare
from stribeck.core.diagnosis.nominal import fit_nominal
from stribeck.core.diagnosis.remainder import fit_remainder
from stribeck.core.diagnosis.verdict import plausibility
from stribeck.core.errors import ParameterError
from stribeck.core.recording.record import record
from stribeck.core.standin import CATALOGUE, make_effect
from stribeck.core.standin.outside import OUTSIDE, DrumRipple, QuadraticDrag, StrokeForce
from stribeck.core.standin.scenarios import build_standin

ROOT = Path(__file__).resolve().parents[1]
SEED = 11  # not the tuning seed


@pytest.fixture(scope="module")
def null_rec():
    return prepare(record("gap-probe", build_standin(None, (), seed=SEED), seed=SEED))


@pytest.fixture(scope="module")
def drag_probe():
    return record("gap-probe", build_standin(None, (QuadraticDrag(c_A_per_rps2=4e-4),), seed=SEED), seed=SEED)


def test_outside_effects_are_not_in_the_catalogue():
    assert not set(OUTSIDE) & set(CATALOGUE)
    for name in OUTSIDE:
        with pytest.raises(ParameterError, match="unknown effect"):
            make_effect(name)
    assert {c.variable for c in OUTSIDE.values()} == {"position", "speed", "angle"}


def test_core_diagnosis_never_imports_the_outside_effects():
    """Only the benchmark harness (which makes the recordings) may know them; the diagnosis
    itself is not told, neither in its source nor by a module it pulls in."""
    here = ROOT / "stribeck" / "core" / "diagnosis"
    for path in sorted(here.rglob("*.py")):
        if path.name == "benchmark.py":
            continue
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module or ""] + [f"{node.module}.{a.name}" for a in node.names]
            assert not any("outside" in n for n in names), (path.name, names)
        text = path.read_text()
        for name, cls in OUTSIDE.items():  # nor their names or classes
            assert name not in text and cls.__name__ not in text, (path.name, name)
    mods = [".".join(p.relative_to(here).with_suffix("").parts) for p in sorted(here.rglob("*.py"))]
    mods = [m for m in mods if m.rsplit(".", 1)[-1] not in ("benchmark", "__init__")]
    code = (
        "import sys\n"
        + "".join(f"import stribeck.core.diagnosis.{m}\n" for m in mods)
        + "import stribeck.core.standin, stribeck.core.standin.model\n"
        + "print('stribeck.core.standin.outside' in sys.modules)"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert p.returncode == 0, p.stderr[-800:]
    assert p.stdout.strip() == "False"


def test_a_zero_outside_effect_changes_nothing_and_a_real_one_does():
    base = record("gap-probe", build_standin(None, (), seed=3, noise=False), seed=3)
    zero = (StrokeForce(slope_A_per_m=0.0), QuadraticDrag(c_A_per_rps2=0.0), DrumRipple(amplitude_A=0.0))
    same = record("gap-probe", build_standin(None, zero, seed=3, noise=False), seed=3)
    assert np.array_equal(base["omega"], same["omega"]) and np.array_equal(base["u"], same["u"])
    sd = build_standin(None, (StrokeForce(slope_A_per_m=0.5),), seed=3, noise=False)
    assert [e.name for e in sd.effects] == ["stroke_force"]
    moved = record("gap-probe", sd, seed=3)
    assert not np.allclose(base["u"], moved["u"])


def test_remainder_names_a_force_along_the_stroke(null_rec):
    """A synthetic residual of 0.4 A per m of travel on a null probe: one term, 'x'."""
    rng = np.random.default_rng(0)
    x = null_rec.x - null_rec.x.mean()
    rem = fit_remainder(null_rec, 0.4 * x + rng.normal(0.0, 2e-3, null_rec.n))
    assert rem["variable"] == "position"
    top = rem["terms"][0]
    assert top["term"] == "x" and top["coefficient_A"] == pytest.approx(0.4, rel=0.05)
    assert "A per m of travel, both directions" in top["text"]
    assert rem["heldout_shrink"] > 0.8 and len(rem["terms"]) <= 2


def test_remainder_merges_a_drum_harmonic(null_rec):
    ph = 2 * np.pi * 2 * null_rec.theta / 6.0  # 2 per drum rev = 1/3 per motor rev
    rem = fit_remainder(null_rec, 0.02 * np.sin(ph + 1.0))
    assert rem["variable"] == "angle"
    assert rem["terms"][0]["term"] == "ripple at 2 per drum rev"
    assert rem["terms"][0]["coefficient_A"] == pytest.approx(0.02, rel=0.05)


def test_refit_plausibility_flags_a_refit_that_absorbed_a_drag_not_a_null(null_rec, drag_probe):
    nom = fit_nominal(null_rec, null_rec.fit)
    p = plausibility(null_rec, null_rec.u, nom, None)
    assert not p["implausible"], p  # omega_s weakly identified on a null probe: not flagged
    assert all(not m["identified"] for m in p["moved"])
    rec = prepare(drag_probe)
    nom = fit_nominal(rec, rec.fit)
    p = plausibility(rec, rec.u, nom, None)
    assert p["implausible"]
    fv = next(m for m in p["moved"] if m["parameter"] == "F_v_A_per_rps")
    assert fv["identified"] and fv["ratio"] > 3.0


@pytest.fixture(scope="module")
def drag_doc(drag_probe):
    from stribeck.core.diagnosis.pipeline import diagnose

    return diagnose(drag_probe, closed_loop=False).to_json()


@pytest.mark.slow
def test_diagnosis_says_a_drag_is_not_in_the_catalogue(drag_doc):
    doc = drag_doc
    v = doc["verdict"]
    assert doc["outside_catalogue"] is True and v["outside_catalogue"] is True
    assert v["text"].startswith("not in the catalogue: the remainder is")
    assert doc["remainder"]["variable"] == "speed"
    top = doc["remainder"]["terms"][0]  # against the datasheet's curve: the drag itself
    assert top["term"] == "omega*|omega|" and top["coefficient_A"] == pytest.approx(4e-4, rel=0.15)
    assert doc["plausibility"]["implausible"]
    assert any("F_v" in w for w in v["why"])
    assert doc["explained_share"] == pytest.approx(1.0 - doc["gap"]["unexplained"])


@pytest.mark.slow
def test_report_and_panel_show_the_verdict_first(drag_doc, tmp_path):
    from stribeck.core.diagnosis.report import format_diagnosis, write_report
    from stribeck.web.tabs.diagnose_view import summary_html

    text = format_diagnosis(drag_doc)
    assert text.splitlines()[0] == f"verdict: {drag_doc['verdict']['text']}"
    assert "omega*|omega|" in text or "omega^3" in text
    page = write_report(drag_doc, None, tmp_path).read_text()
    assert page.index("<h2>Verdict</h2>") < page.index("<h2>Recording</h2>")
    assert summary_html(drag_doc).startswith("<p><b>not in the catalogue: the remainder is")


def test_an_effect_that_grows_the_common_gap_is_not_found():
    from stribeck.core.diagnosis.candidates import Fitted
    from stribeck.core.diagnosis.selection import _top

    def entry(name, score, shrink):
        f = Fitted(name, "x", {}, 1, 1.0, 0.1, np.zeros(3))
        return (f, {"significant": True, "score": score}, shrink)

    bad, good = entry("backlash", 0.95, -0.25), entry("thermal_drift", 0.7, 0.6)
    assert [e[0].name for e in _top([bad, good])] == ["thermal_drift"]
    assert _top([bad]) == []
    assert [e[0].name for e in _top([entry("backlash", 0.95, -0.005)])] == ["backlash"]  # within 1 %


@pytest.mark.slow
def test_candidates_are_scored_against_a_refit_held_to_the_tolerances_too(drag_doc):
    """Against the refit held within 5 % of the datasheet, the drag the free refit swallowed is
    a gap again: an asymmetry (a catalogue effect) closes some of it, but not all: the
    verdict names the best one beside the free refit's finding."""
    by = {e["name"]: e for e in drag_doc["effects"]}
    assert by["string_compliance"]["heldout_shrink_held"] is None  # no additive regressors
    assert by["dynamic_friction"]["heldout_shrink_held"] is None  # its regressors refit the whole curve
    assert drag_doc["plausibility"]["gap_held_refit"] > drag_doc["gap"]["before"]
    best = drag_doc["verdict"]["best_against_held_refit"]
    held = [e["heldout_shrink_held"] for e in drag_doc["effects"] if e["heldout_shrink_held"] is not None]
    assert best["shrink"] == max(held)
    assert best["shrink"] < 0.9
    assert any(best["name"] in w for w in drag_doc["verdict"]["why"])


def test_against_the_held_refit_the_effect_there_closes_its_gap():
    from stribeck.core.diagnosis.candidates import CANDIDATES
    from stribeck.core.diagnosis.verdict import held_refit, held_scores

    e = make_effect("direction_asymmetry", ratio=0.2)
    rec = prepare(record("gap-probe", build_standin(None, (e,), seed=SEED), seed=SEED))
    nom = fit_nominal(rec, rec.fit)
    cands = {n: CANDIDATES[n](rec, nom) for n in ("direction_asymmetry", "cogging", "payload")}
    s = held_scores(rec, cands, held_refit(rec, rec.u, nom.omega_s_rps))["shrink"]
    assert s["direction_asymmetry"] > 0.4  # the held curve keeps the unit spread within 5 %
    assert s["cogging"] < 0.05 and s["payload"] < 0.05


@pytest.mark.slow
def test_a_known_effect_beside_an_unknown_one_is_found_and_the_rest_said():
    """An effect outside the catalogue does not hide a known one: cogging beside a drag is found,
    and the verdict says both."""
    from stribeck.core.diagnosis.pipeline import diagnose

    rng = np.random.default_rng(5)
    effects = (CATALOGUE["cogging"].draw(rng), QuadraticDrag.draw(rng))
    doc = diagnose(record("gap-probe", build_standin(None, effects, seed=5), seed=5), closed_loop=False).to_json()
    assert doc["found"] == ["cogging"] and doc["outside_catalogue"]
    assert doc["verdict"]["text"].startswith("explained in part by cogging (")
    assert "the rest is not in the catalogue: " in doc["verdict"]["text"]
    assert doc["remainder"]["variable"] == "speed"
