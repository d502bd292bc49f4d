import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def stribeck(*args, check=True):
    p = subprocess.run([sys.executable, "-m", "stribeck.cli", *args], capture_output=True, text=True, cwd=ROOT)
    if check:
        assert p.returncode == 0, p.stderr
    return p


@pytest.mark.slow
def test_table1_json_shape_and_plots(tmp_path):
    doc = json.loads(stribeck("table1", "--json", "--plot", str(tmp_path)).stdout)
    for gs in ("sim", "exp"):
        assert set(doc[gs]) >= {"pid_rms_rps", "nfl_rms_rps", "nfl_paper_weights_rms_rps", "improvement"}
    assert set(doc["training"]) >= {"epochs", "final_sse", "W1", "W2", "baselines"}
    assert set(doc["training"]["baselines"]) == {"lbfgs", "adam"}
    assert doc["identification"]["pairs"] == 136 and doc["identification"]["max_abs_x_m"] < 0.15
    for f in doc["plots"]:
        assert Path(f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_track_with_weights_file(tmp_path):
    w = tmp_path / "w.json"
    w.write_text(json.dumps({"W1": [[3.12, 0], [0.0006, 0], [0, 11308]], "W2": [-0.018, 2.05, 0.11]}))
    doc = json.loads(stribeck("track", "--controller", "nfl", "--weights", str(w), "--cycles", "2", "--json").stdout)
    assert len(doc["cycle_rms_rps"]) == 2 and 0 < doc["mean_rms_rps"] < 2


def test_identify_then_train_from_file(tmp_path):
    data = tmp_path / "ident.json"
    stribeck("identify", "--out", str(data))
    weights = tmp_path / "w.json"
    doc = json.loads(stribeck("train", "--data", str(data), "--out", str(weights), "--no-baselines", "--json").stdout)
    assert doc["epochs"] <= 236 and json.loads(weights.read_text())["W1"][2][0] == 0.0


@pytest.mark.parametrize(
    "args",
    [
        ["track", "--controller", "foo"],
        ["track", "--controller", "pid", "--kp", "nan"],
        ["track", "--controller", "pid", "--ki", "inf"],
        ["track", "--controller", "nfl", "--kd", "0.1"],
        ["track", "--controller", "nfl", "--weights", "MALFORMED"],
        ["track", "--controller", "nfl", "--weights", "/nonexistent/w.json"],
        ["track", "--controller", "pid", "--cycles", "0"],
        ["train", "--data", "MALFORMED"],
        ["nosuchcommand"],
    ],
)
def test_bad_input_one_line_error(tmp_path, args):
    bad = tmp_path / "bad.json"
    bad.write_text('{"W1": [[1, 2], [3]], "W2": 5')
    args = [str(bad) if a == "MALFORMED" else a for a in args]
    p = stribeck(*args, check=False)
    assert p.returncode == 2
    assert "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert "error" in p.stderr


def test_bench_quick_prints_figures_and_ratios():
    doc = json.loads(stribeck("bench", "--quick", "--json").stdout)
    assert doc["ns_per_step"] > 0 and doc["realtime_factor"] > 0
    assert doc["speedup_vs_python"] > 1 and doc["speedup_vs_control"] > 1
    # the baselines run the same loop: same trajectory
    assert doc["baselines"]["python_max_abs_diff_rps"] == 0.0
    assert doc["baselines"]["control_max_abs_diff_rps"] < 1e-9


@pytest.mark.slow
def test_record_writes_csv_and_mcap_that_name_no_effect_unless_labelled(tmp_path):
    from stribeck.core.recording.csv_io import read_csv
    from stribeck.core.recording.mcap_read import read_recording

    out = tmp_path / "probe.csv"
    doc = json.loads(
        stribeck(
            "record", "--rig", "standin", "--effect", "cogging:amplitude_A=0.02,per_rev=9", "--protocol", "tracking",
            "--seed", "4", "--rate", "2000", "--out", str(out), "--json",
        ).stdout
    )  # fmt: skip
    tr = read_csv(out)
    assert tr.meta == {"source": "stand-in", "protocol": "tracking"}
    assert set(tr.signals) == {"t", "u", "omega", "theta", "x", "i", "omega_ref"}
    assert abs(1 / (tr["t"][1] - tr["t"][0]) - 2000) < 1 and doc["samples"] == len(tr)
    mc = tmp_path / "probe.mcap"
    stribeck(
        "record", "--rig", "standin", "--scenario", "lab-rig", "--protocol", "tracking", "--label", "--out", str(mc)
    )
    rec = read_recording(mc)
    meta = rec.metadata["stribeck.recording"]
    assert meta["protocol"] == "tracking" and "dynamic_friction" in meta["effects"]
    assert len(rec.trace) > 50_000 and not list(tmp_path.glob("*.part"))
    for bad in (["--effect", "nope"], ["--rate", "20000"], ["--out", str(tmp_path / "x.txt")], ["--scenario", "x"]):
        args = ["record", "--rig", "standin", "--protocol", "tracking", "--out", str(tmp_path / "b.csv"), *bad]
        p = stribeck(*args, check=False)
        assert p.returncode == 2 and "error" in p.stderr and "Traceback" not in p.stderr
    assert not (tmp_path / "b.csv").exists()
