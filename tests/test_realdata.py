"""Real-data diagnosis: EMPS reference figures reproduced, held-out improvement, bad files refused,
HSM150 and rack-and-pinion summaries finite and honest about their limits."""

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from stribeck.core.diagnosis import realdata as rd
from stribeck.core.errors import DataError

REAL = Path(os.environ.get("STRIBECK_REAL_DATA") or Path(__file__).resolve().parents[1].parent / "shared/data/real")
EST = REAL / "emps" / "emps_estimation_1kHz.csv"
VAL = REAL / "emps" / "emps_validation_pulses_1kHz.csv"

needs_emps = pytest.mark.skipif(not (EST.is_file() and VAL.is_file()), reason=f"EMPS data not found under {REAL}")


@pytest.fixture(scope="module")
def emps():
    return rd.diagnose_emps(EST, VAL)


@needs_emps
def test_reference_parameters_reproduced():
    fit = rd.fit_emps_reference(rd.load_emps(EST))
    assert fit.M_kg == pytest.approx(95.1089, rel=0.02)
    assert fit.Fv_Nspm == pytest.approx(203.5034, rel=0.05)
    assert fit.Fc_N == pytest.approx(20.3935, rel=0.05)
    assert abs(fit.offset_N - (-3.1648)) < 0.5
    assert fit.relative_error == pytest.approx(0.0408, abs=0.003)
    assert fit.condition_number == pytest.approx(25.99, rel=0.05)
    assert 0 < fit.M_kg_std < 0.5 and 0 < fit.Fc_N_std < 0.5


@needs_emps
def test_cross_validation_of_reference_model():
    fit = rd.fit_emps_reference(rd.load_emps(EST))
    assert rd.force_error(fit, rd.load_emps(VAL)) == pytest.approx(0.0598, abs=0.003)


@needs_emps
def test_diagnosis_improves_held_out_run(emps):
    v = emps["validation"]
    assert v["force_error_after"] < v["force_error_before"] < 0.07
    assert emps["top_effect"] == emps["effects"][0]["name"]
    scores = [e["score"] for e in emps["effects"]]
    assert scores == sorted(scores, reverse=True)
    names = {e["name"] for e in emps["effects"]}
    assert {"direction_asymmetry", "stribeck_curve", "position_friction", "dynamic_friction"} <= names
    for k in ("M_kg", "Fv_Nspm", "Fc_N", "offset_N", "M_kg_std", "relative_error", "condition_number"):
        assert math.isfinite(emps["nominal"][k])
    assert "Butterworth" in emps["nominal"]["procedure"] and "decimate" in emps["nominal"]["procedure"]
    json.dumps(emps)


@needs_emps
def test_asymmetric_model_close_to_benchmark(emps):
    asym = next(e for e in emps["effects"] if e["name"] == "direction_asymmetry")
    ref = rd.REFERENCE_FIGURES["direction_asymmetry"]
    for k in ("M_kg", "Fv_pos_Nspm", "Fc_pos_N", "Fv_neg_Nspm", "Fc_neg_N"):
        assert asym["params"][k] == pytest.approx(ref[k], rel=0.02)
    assert asym["estimation_relative_error"] == pytest.approx(0.0311, abs=0.003)


def _write(path, header, rows):
    path.write_text(header + "\n" + "\n".join(",".join(f"{x:.9g}" for x in r) for r in rows) + "\n")
    return path


def _good_rows(n=2000):
    t = np.arange(n) * 1e-3
    q = 0.1 * np.sin(t)
    return np.column_stack([t, q, q, np.cos(t), 35.15 * np.cos(t)])


HEADER = ",".join(rd.EMPS_COLUMNS)


def test_small_synthetic_file_loads(tmp_path):
    run = rd.load_emps(_write(tmp_path / "ok.csv", HEADER, _good_rows()))
    assert run.t_s.size == 2000 and run.dt_s == pytest.approx(1e-3)


def test_truncated_file_refused(tmp_path):
    p = _write(tmp_path / "short.csv", HEADER, _good_rows(100))
    with pytest.raises(DataError, match="rows"):
        rd.load_emps(p)
    p = _write(tmp_path / "cut.csv", HEADER, _good_rows())
    p.write_text(p.read_text() + "2.0,0.1,0.1\n")
    with pytest.raises(DataError, match="malformed"):
        rd.load_emps(p)


def test_missing_column_refused(tmp_path):
    p = _write(tmp_path / "cols.csv", "t_s,q_ref_m,q_meas_m,u_cmd_V", _good_rows()[:, :4])
    with pytest.raises(ValueError, match="force_N"):
        rd.load_emps(p)


def test_nan_refused(tmp_path):
    rows = _good_rows()
    rows[500, 2] = np.nan
    with pytest.raises(DataError, match="non-finite"):
        rd.load_emps(_write(tmp_path / "nan.csv", HEADER, rows))


@pytest.mark.parametrize("kind", ["backwards", "repeated"])
def test_bad_time_refused(tmp_path, kind):
    rows = _good_rows()
    rows[700, 0] = rows[699, 0] - (1e-3 if kind == "backwards" else 0.0)
    with pytest.raises(DataError, match="strictly increasing"):
        rd.load_emps(_write(tmp_path / "t.csv", HEADER, rows))


def _finite_numbers(obj):
    if isinstance(obj, dict):
        return [x for v in obj.values() for x in _finite_numbers(v)]
    if isinstance(obj, list):
        return [x for v in obj for x in _finite_numbers(v)]
    return [obj] if isinstance(obj, float) else []


@pytest.mark.skipif(not (REAL / "hsm150").is_dir(), reason="hsm150 data not found")
def test_hsm150_summary():
    d = rd.diagnose_hsm150(REAL / "hsm150")
    json.dumps(d)
    assert all(math.isfinite(x) for x in _finite_numbers(d))
    for side in ("positive", "negative"):
        f = d["friction_from_measured_torque"][side]
        assert 0 < f["Tc_Nm"] < 0.1 and 0 < f["B_Nms_per_rad"] < 1e-3 and f["Tc_Nm_std"] > 0
    assert 1e-5 < d["inertia"]["J_kgm2_mean"] < 1e-3
    assert d["cannot_say"] and all(c["why"] for c in d["cannot_say"])


@pytest.mark.skipif(not (REAL / "rack_pinion_mnich").is_dir(), reason="rack-and-pinion data not found")
def test_rack_pinion_summary():
    d = rd.diagnose_rack_pinion(REAL / "rack_pinion_mnich")
    json.dumps(d)
    assert all(math.isfinite(x) for x in _finite_numbers(d))
    assert 15 < d["mass_free"]["m_kg"] < 35 and d["mass_free"]["Fc_N"] > 0 and d["mass_free"]["Fv_Nspm"] > 0
    assert d["cannot_say"] and all(c["why"] for c in d["cannot_say"])


@pytest.mark.slow
@pytest.mark.skipif(not (REAL / "hsm150").is_dir(), reason="hsm150 data not found")
def test_hsm150_on_the_command_line_reads_as_text_and_writes_its_report(tmp_path):
    import subprocess
    import sys

    def run(*args):
        return subprocess.run(
            [sys.executable, "-m", "stribeck.cli", "diagnose", str(REAL / "hsm150"), "--adapter", "hsm150", *args],
            capture_output=True,
            text=True,
            check=True,
        ).stdout

    text = run("--report", str(tmp_path / "rep"))
    assert text.startswith("dataset: HSM150") and "inertia.J_kgm2_mean:" in text
    assert (tmp_path / "rep" / "diagnosis.txt").read_text().startswith("dataset: HSM150")
    doc = json.loads(run("--json"))
    assert doc["dataset"].startswith("HSM150") and "report" not in doc


@needs_emps
def test_the_remainder_names_the_drive_compliance_and_halves_the_held_out_error(emps):
    """What direction asymmetry leaves on EMPS, in named terms chosen on the estimation run
    alone: first a force leading the acceleration by under a millisecond (the drive's
    compliance, which the rigid model cannot hold), and together the terms take the pulse
    run's force error below the 5.66 % that the rigid model reaches even refitted on it."""
    rem = emps["remainder"]
    assert rem["base"] == "direction_asymmetry"
    first = rem["terms"][0]
    assert first["term"] == "jerk" and first["variable"] == "acceleration"
    lag_ms = 1e3 * first["coefficient"] / emps["nominal"]["M_kg"]
    assert 0.2 < lag_ms < 3.0, first
    assert first["heldout_force_error_with_it"] < rem["heldout_force_error_base"]
    assert rem["heldout_force_error_base"] == pytest.approx(emps["validation"]["force_error_after"])
    assert rem["heldout_force_error"] < 0.045  # the rigid model refitted on the pulse run: 0.0566
    errors = [t["heldout_force_error_with_it"] for t in rem["terms"]]
    assert errors[-1] == pytest.approx(rem["heldout_force_error"])
    assert all(t["unit"] and t["text"] for t in rem["terms"])


def _write_csv(path: Path, cols: dict, opener=open) -> None:
    names = list(cols)
    with opener(path, "wt") as f:
        f.write(",".join(names) + "\n")
        for row in zip(*(cols[n] for n in names), strict=True):
            f.write(",".join(repr(float(x)) for x in row) + "\n")


@pytest.mark.slow
@pytest.mark.skipif(not (REAL / "hsm150").is_dir(), reason="hsm150 data not found")
def test_hsm150_remainder_finds_nothing_in_the_data_and_a_ripple_put_into_them(tmp_path):
    """The remainder of the real runs: nothing the library carries to a held-out repeat. The
    same runs with a 3-per-rev torque ripple of 4 mN m (a tenth of the Coulomb torque) added to
    the measured torque: the remainder names the angle, the order and about the amplitude."""
    import gzip

    d = rd.diagnose_hsm150(REAL / "hsm150")
    rem = d["remainder"]
    assert rem["terms"] == [] and rem["finds"].startswith("nothing") and 0 < rem["heldout_rms"] < 0.05
    assert rem["run_offset_std_Nm"] > 0 and len(rem["run_offsets_Nm"]) == 12
    for f in sorted((REAL / "hsm150").glob("idf_*.csv.gz")):
        c = rd.read_table(f, ("t_s", "pos_ref_rad", "pos_rad", "vel_rad_per_s", "torque_cmd_Nm", "torque_meas_Nm"))
        c["torque_meas_Nm"] = c["torque_meas_Nm"] + 0.004 * np.cos(3 * c["pos_rad"] + 0.5)
        _write_csv(tmp_path / f.name, c, gzip.open)
    rem = rd.diagnose_hsm150(tmp_path)["remainder"]
    ripple = [t for t in rem["terms"] if t["term"].endswith("(3 x angle)")]
    assert ripple and all(t["variable"] == "angle" for t in ripple), rem["finds"]
    assert math.hypot(*(t["coefficient"] for t in ripple)) == pytest.approx(0.004, rel=0.15)


@pytest.mark.skipif(not (REAL / "rack_pinion_mnich").is_dir(), reason="rack-and-pinion data not found")
def test_rack_pinion_remainder_is_small_in_the_stroke_and_finds_a_force_put_into_it(tmp_path):
    """Little in the stroke's force beyond m a + Fc + Fv v holds on alternate segments; a force
    rising by 40 N per second of the stroke, put into the force, comes out as 40 N/s more."""
    src = REAL / "rack_pinion_mnich"
    real = rd.diagnose_rack_pinion(src)["remainder"]
    assert real["heldout_shrink"] < 0.2, real["finds"]
    ni = rd.read_table(src / "ni_force_si.csv", ("t_s", "force_N", "force_raw_V", "input1_V"), min_rows=200)
    ni["force_N"] = ni["force_N"] + 40.0 * (ni["t_s"] - ni["t_s"][0])
    _write_csv(tmp_path / "ni_force_si.csv", ni)
    (tmp_path / "mr_servo_si.csv").write_bytes((src / "mr_servo_si.csv").read_bytes())
    rem = rd.diagnose_rack_pinion(tmp_path)["remainder"]
    got = {t["term"]: t["coefficient"] for t in rem["terms"]}
    was = {t["term"]: t["coefficient"] for t in real["terms"]}
    assert "t" in got and got["t"] - was.get("t", 0.0) == pytest.approx(40.0, rel=0.1), rem["finds"]
    assert rem["heldout_shrink"] > 0.3
