"""`stribeck diagnose FILE --report DIR`: the PNG figures and index.html are written, and every
figure loads in a real (headless) browser."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
REAL = Path(os.environ.get("STRIBECK_REAL_DATA") or ROOT.parent / "shared/data/real")
EMPS = REAL / "emps" / "emps_estimation_1kHz.csv", REAL / "emps" / "emps_validation_pulses_1kHz.csv"
FIGURES = (
    "residual_velocity",
    "residual_position",
    "residual_phase",
    "residual_spectrum",
    "gap_map",
    "residual_time",
    "closed_loop",
)
PNG = b"\x89PNG\r\n\x1a\n"


def diagnose(*args) -> dict:
    p = subprocess.run(
        [sys.executable, "-m", "stribeck.cli", "diagnose", *map(str, args), "--json"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout)


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    from stribeck.core.recording.csv_io import write_csv
    from stribeck.core.recording.record import record
    from stribeck.core.standin import Standin, make_effect

    tmp = tmp_path_factory.mktemp("report")
    tr = record("gap-probe", Standin.unit((make_effect("cogging"),), seed=3), seed=3)
    write_csv(tr, tmp / "cog.csv", tr.meta)
    doc = diagnose(tmp / "cog.csv", "--report", tmp / "rep")
    return doc, tmp / "rep"


def images_loaded(browser, index: Path) -> tuple[list[str], list[bool]]:
    page = browser.new_page()
    page.goto(index.resolve().as_uri())
    page.wait_for_load_state("load")
    srcs = page.evaluate("Array.from(document.images).map(i => i.getAttribute('src'))")
    ok = page.evaluate("Array.from(document.images).map(i => i.complete && i.naturalWidth > 0)")
    page.close()
    return srcs, ok


@pytest.mark.slow
def test_figures_and_index_written(report):
    doc, folder = report
    assert Path(doc["report"]) == folder / "index.html"
    for name in FIGURES:
        png = folder / f"{name}.png"
        assert png.is_file(), name
        assert png.read_bytes()[:8] == PNG, name
    text = (folder / "index.html").read_text()
    for part in ("Ranking of the candidate effects", "cogging", "nrmse_before", "gap-probe"):
        assert part in text
    for name in FIGURES:
        assert f'<img src="{name}.png"' in text


def test_every_figure_loads_in_the_browser(report, browser):
    _, folder = report
    srcs, ok = images_loaded(browser, folder / "index.html")
    assert sorted(srcs) == sorted(f"{n}.png" for n in FIGURES)
    assert all(ok), dict(zip(srcs, ok, strict=True))


@pytest.mark.skipif(not all(f.is_file() for f in EMPS), reason=f"EMPS data not found under {REAL}")
def test_adapter_report(tmp_path, browser):
    doc = diagnose(EMPS[0], "--adapter", "emps", "--validate", EMPS[1], "--report", tmp_path)
    index = Path(doc["report"])
    assert index == tmp_path / "index.html"
    text = index.read_text()
    assert "Validation" in text and doc["top_effect"] in text
    srcs, ok = images_loaded(browser, index)
    assert all(ok), dict(zip(srcs, ok, strict=True))
