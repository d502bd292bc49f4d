"""Recordings exported as MF4 and MAT: every sample, unit, time base and the metadata, read back
by other readers; a recording that does not read exports nothing."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from exportcheck import check_mat, check_mf4

from stribeck.core.errors import DataError
from stribeck.core.names import SIGNAL_UNITS
from stribeck.core.recording.export import export_recording
from stribeck.core.recording.mcap_read import read_recording
from stribeck.core.recording.record import write_recording
from stribeck.core.trace import Trace

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = ROOT / "tests" / "data" / "golden.mcap"


def _every_signal(tmp_path) -> Path:
    """A recording of every logged signal, 2 s at 1 kHz, values that no rounding keeps."""
    rng = np.random.default_rng(5)
    t = np.arange(2000) / 1000.0
    cols = {k: rng.normal(size=t.size) * 10.0 ** rng.integers(-6, 3) for k in SIGNAL_UNITS if k != "t"}
    return write_recording(Trace({"t": t, **cols}, {"source": "sim", "protocol": "tracking"}), tmp_path / "all.mcap")


@pytest.mark.parametrize("fmt, check", [("mf4", check_mf4), ("mat", check_mat)])
def test_an_export_holds_what_the_recording_holds(tmp_path, fmt, check):
    for src in (GOLDEN, _every_signal(tmp_path)):  # a capture's parameter change and event; every signal
        out = tmp_path / f"{src.stem}.{fmt}"
        n = export_recording(src, out, fmt)
        rec = read_recording(src)
        assert n == len(rec.trace)
        check(out, rec)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["all.mcap", f"golden.{fmt}", f"all.{fmt}"])


@pytest.mark.parametrize("fmt", ["csv", "mf4", "mat"])
def test_a_recording_that_does_not_read_exports_nothing(tmp_path, fmt):
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(GOLDEN.read_bytes()[:2000])
    out = tmp_path / f"cut.{fmt}"
    with pytest.raises(DataError, match="not a readable MCAP"):
        export_recording(cut, out, fmt)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cut.mcap"]  # no file, no part of one
    p = subprocess.run(
        [sys.executable, "-m", "stribeck.cli", "trace", "export", str(cut), "--format", fmt],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert p.returncode == 2 and "Traceback" not in p.stderr and "not a readable MCAP" in p.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cut.mcap"]


def test_the_command_line_exports_each_format(tmp_path):
    for fmt in ("mf4", "mat"):
        out = tmp_path / f"g.{fmt}"
        p = subprocess.run(
            [sys.executable, "-m", "stribeck.cli", "trace", "export", str(GOLDEN), "--format", fmt, "--out", str(out)],
            cwd=ROOT,
            capture_output=True,
            text=True,
        )
        assert p.returncode == 0 and f"wrote 100 samples to {out}" in p.stdout, p.stderr[-400:]
        (check_mf4 if fmt == "mf4" else check_mat)(out, read_recording(GOLDEN))
    p = subprocess.run([sys.executable, "-m", "stribeck.cli", "trace", "export", str(GOLDEN)], cwd=ROOT,
                       capture_output=True, text=True)  # fmt: skip
    assert p.returncode == 2 and "needs --format (csv, mf4, mat)" in p.stderr


@pytest.mark.slow
def test_a_diagnosis_of_an_export_is_that_of_its_recording(tmp_path):
    """MF4 and MAT carry what the diagnosis reads, the protocol too: the same trace, sample for
    sample, and (the diagnosis being a function of it) the same document, diagnosed for MF4."""
    from stribeck.core.diagnosis.data import load
    from stribeck.core.diagnosis.pipeline import diagnose
    from stribeck.core.recording.record import record
    from stribeck.core.standin import Standin, make_effect

    tr = record("gap-probe", Standin.unit((make_effect("cogging"),), seed=3), seed=3)
    src = write_recording(tr, tmp_path / "probe.mcap")
    traces = {"mcap": load(src)}
    for fmt in ("mf4", "mat"):
        export_recording(src, tmp_path / f"probe.{fmt}", fmt)
        traces[fmt] = load(tmp_path / f"probe.{fmt}")
    for fmt, trace in traces.items():
        assert trace.meta == {"source": "stand-in", "protocol": "gap-probe"}, (fmt, trace.meta)
        assert set(trace.signals) == set(traces["mcap"].signals), fmt
        assert all(np.array_equal(trace[k], traces["mcap"][k]) for k in trace.signals), fmt
    docs = {fmt: diagnose(traces[fmt], closed_loop=False).to_json() for fmt in ("mcap", "mf4")}
    for d in docs.values():
        d.pop("elapsed_s")
    assert docs["mcap"]["top_effect"] == "cogging" and docs["mf4"] == docs["mcap"]


def test_a_file_without_the_interchange_signals_is_refused_by_name(tmp_path):
    from asammdf import MDF, Signal
    from scipy.io import savemat

    from stribeck.core.diagnosis.data import load

    t = np.arange(6000) / 1000.0
    mdf = MDF(version="4.10")
    mdf.append([Signal(np.zeros_like(t), t, name="u", unit="A")])
    mdf.save(tmp_path / "no_omega.mf4")
    savemat(tmp_path / "no_u.mat", {"t": t, "omega": t})
    (tmp_path / "foreign.mf4").write_bytes(b"\x89PNG\r\n\x1a\n not an MDF")
    (tmp_path / "foreign.mat").write_bytes(b"MATLAB 5.0 MAT-file, cut")
    for name, why in (("no_omega.mf4", "no omega signal"), ("no_u.mat", "no u signal"),
                      ("foreign.mf4", "not a readable MF4"), ("foreign.mat", "not a readable MAT")):  # fmt: skip
        with pytest.raises(DataError, match=why):
            load(tmp_path / name)


@pytest.mark.parametrize("fmt", ["csv", "mf4", "mat"])
def test_a_recording_of_many_blocks_comes_out_whole(tmp_path, monkeypatch, fmt):
    """Spilled and written a block at a time (blocks of 700 and 300 samples here, 2000 in all):
    every sample where it was, across the blocks' seams."""
    from stribeck.core.recording import csv_io, mcap_read, mf4_write
    from stribeck.core.recording.csv_io import read_csv

    monkeypatch.setattr(mcap_read, "SPILL_BLOCK", 700)
    monkeypatch.setattr(mf4_write, "BLOCK", 300)
    monkeypatch.setattr(csv_io, "ROWS_AT_ONCE", 300)
    src = _every_signal(tmp_path)
    out = tmp_path / f"all.{fmt}"
    assert export_recording(src, out, fmt) == 2000
    rec = read_recording(src)
    if fmt == "csv":
        back = read_csv(out)
        assert all(np.allclose(back[k], rec.trace[k], rtol=1e-9, atol=0) for k in rec.trace.signals)
    else:
        (check_mf4 if fmt == "mf4" else check_mat)(out, rec)
