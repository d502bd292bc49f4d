"""The diagnosis's JSON pinned: the whole document of a few small fixed recordings (every key,
every value; floats to a tight relative tolerance) against golden files made from the code
before its steps were split, so that a restructuring shows up as a difference here.

Cases: a stand-in gap probe with cogging (the closed loop and the signals kept for the report),
a gear play with a drift beside it (the second effect), a quadratic drag (outside the catalogue:
the remainder against the datasheet), a recording without protocol (the time-shifted
surrogates), and the three measured data sets where their files are at hand.

Regenerate (only when the JSON is meant to change): ``python tests/test_diagnosis_json.py``.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = ROOT / "tests" / "data" / "diagnosis_golden.json"
REAL = Path(os.environ.get("STRIBECK_REAL_DATA") or ROOT.parent / "shared/data/real")
SEED = 11
RTOL = 1e-5
"""relative tolerance of a float against its golden value (fractions of it): BLAS's kernels
differ between CPUs, and an AMD EPYC gave scores 1.7e-6 apart from the golden's machine's"""
ATOL = 1e-12
"""absolute tolerance, for values that are zero up to rounding [their unit]"""
VOLATILE = ("elapsed_s",)
"""keys whose values are wall times, left out of the comparison"""


def _probe(effects, protocol: str = "gap-probe"):
    from stribeck.core.recording.record import record
    from stribeck.core.standin.scenarios import build_standin

    return record(protocol, build_standin(None, tuple(effects), seed=SEED), seed=SEED)


def _series_summary(series) -> dict:
    """The signals kept for the report, in a few numbers each (length, sum, sum of squares)."""
    keys = ("t", "omega", "u", "theta", "x", "moving", "fit", "u_nominal", "u_after")
    keys += ("omega_sim_before", "omega_sim_after")
    out = {}
    for k in keys:
        v = getattr(series, k)
        if v is not None:
            a = np.asarray(v, dtype=float)
            out[k] = [len(a), float(a.sum()), float((a * a).sum())]
    return out


def _cogging():
    from stribeck.core.standin import make_effect

    return _probe((make_effect("cogging", amplitude_A=0.018, per_rev=11, phase_rad=1.0),))


def _backlash_and_drift():
    from stribeck.core.standin import make_effect

    return _probe((make_effect("backlash", gap_rev=0.018), make_effect("thermal_drift", fall_per_min=0.3)))


def _quadratic_drag():
    from stribeck.core.standin.outside import QuadraticDrag

    return _probe((QuadraticDrag(c_A_per_rps2=4e-4),))


def _no_protocol():
    from stribeck.core.recording.record import record
    from stribeck.core.standin import Standin
    from stribeck.core.trace import Trace

    tr = record("tracking", Standin.unit((), seed=2), seed=2)
    return Trace({k: tr[k] for k in ("t", "u", "omega")}, {"source": "rig"})


RIG_CASES = {
    "cogging": (_cogging, {"keep_series": True}),
    "backlash_and_drift": (_backlash_and_drift, {"closed_loop": False}),
    "quadratic_drag": (_quadratic_drag, {"closed_loop": False}),
    "no_protocol": (_no_protocol, {}),
}
"""name -> (the recording's maker, diagnose's keyword arguments)"""


def _rig_doc(tr, kw: dict) -> dict:
    from stribeck.core.diagnosis.pipeline import diagnose

    got = diagnose(tr, **kw)
    doc = got.to_json()
    if kw.get("keep_series"):
        doc["_series_summary"] = _series_summary(got.series)
    return doc


REAL_CASES = {
    "emps": lambda rd: rd.diagnose_emps(
        REAL / "emps" / "emps_estimation_1kHz.csv", REAL / "emps" / "emps_validation_pulses_1kHz.csv"
    ),
    "hsm150": lambda rd: rd.diagnose_hsm150(REAL / "hsm150"),
    "rack_pinion": lambda rd: rd.diagnose_rack_pinion(REAL / "rack_pinion_mnich"),
}
REAL_FILES = {
    "emps": REAL / "emps" / "emps_validation_pulses_1kHz.csv",
    "hsm150": REAL / "hsm150" / "idf_pos_0.06_1.csv.gz",
    "rack_pinion": REAL / "rack_pinion_mnich" / "ni_force_si.csv",
}


def _real_doc(name: str) -> dict:
    from stribeck.core.diagnosis import realdata

    return REAL_CASES[name](realdata)


def _normal(doc) -> object:
    """The document as JSON reads it back (tuples become lists, numpy scalars floats)."""
    return json.loads(json.dumps(doc, default=str))


def _strip(doc):
    if isinstance(doc, dict):
        return {k: _strip(v) for k, v in doc.items() if k not in VOLATILE}
    if isinstance(doc, list):
        return [_strip(v) for v in doc]
    return doc


def _differences(got, want, path: str = "$") -> list[str]:
    if isinstance(want, dict):
        if not isinstance(got, dict):
            return [f"{path}: {type(got).__name__} instead of an object"]
        if list(got) != list(want):
            return [f"{path}: keys {list(got)} instead of {list(want)}"]
        return [d for k in want for d in _differences(got[k], want[k], f"{path}.{k}")]
    if isinstance(want, list):
        if not isinstance(got, list) or len(got) != len(want):
            return [f"{path}: {got!r:.200} instead of a list of {len(want)}"]
        return [d for j, (g, w) in enumerate(zip(got, want, strict=True)) for d in _differences(g, w, f"{path}[{j}]")]
    if isinstance(want, float) and isinstance(got, int | float) and not isinstance(got, bool):
        if math.isnan(want) and math.isnan(got):
            return []
        if got == want or math.isclose(got, want, rel_tol=RTOL, abs_tol=ATOL):
            return []
        return [f"{path}: {got!r} instead of {want!r}"]
    if type(got) is not type(want) or got != want:
        return [f"{path}: {got!r:.200} instead of {want!r:.200}"]
    return []


@pytest.fixture(scope="module")
def golden() -> dict:
    return json.loads(GOLDEN.read_text())


def _check(got: dict, want: dict) -> None:
    diffs = _differences(_strip(_normal(got)), want)
    assert not diffs, "\n".join(diffs[:40])


SLOW = ("cogging", "backlash_and_drift", "quadratic_drag")
"""the cases that take 20 s or more here"""


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow) if n in SLOW else n for n in RIG_CASES])
def test_the_rig_diagnosis_json_is_the_pinned_one(name, golden):
    make, kw = RIG_CASES[name]
    _check(_rig_doc(make(), kw), golden[name])


@pytest.mark.parametrize("name", list(REAL_CASES))
def test_the_measured_drives_json_is_the_pinned_one(name, golden):
    if not REAL_FILES[name].is_file():
        pytest.skip(f"{name} data not found under {REAL}")
    _check(_real_doc(name), golden[name])


def main() -> None:
    """Write the golden file from the code as it is now."""
    out = {}
    for name, (make, kw) in RIG_CASES.items():
        out[name] = _strip(_normal(_rig_doc(make(), kw)))
        print(name, "done", flush=True)
    for name in REAL_CASES:
        out[name] = _strip(_normal(_real_doc(name)))
        print(name, "done", flush=True)
    GOLDEN.parent.mkdir(parents=True, exist_ok=True)
    GOLDEN.write_text(json.dumps(out, indent=1) + "\n")
    print(GOLDEN, GOLDEN.stat().st_size, "bytes")


if __name__ == "__main__":
    from stribeck.core.numba_cache import use_numba_cache_dir

    use_numba_cache_dir()  # as conftest.py does, before a compiled module is imported
    main()
