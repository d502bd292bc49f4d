"""The panel in a real browser: Playwright drives Debian's chromium against a served page."""

import re
import time
from pathlib import Path

import httpx
import numpy as np
import pytest
from pagekit import ARTIFACTS, T, charts, gain_box, open_page, until
from serverutil import app_of, running_server, wait_state

from stribeck.bench.subprocess_server import free_port


def display(page, name: str) -> str:
    return page.locator(f"[data-display='{name}']").inner_text(timeout=T)


@pytest.mark.animated
def test_page_loads_and_is_drawn(browser, served):
    _, url, _ = served
    page = open_page(browser, url)
    page.locator("canvas").first.wait_for(timeout=T)
    time.sleep(3)  # let the scene render a few frames
    ARTIFACTS.mkdir(exist_ok=True)
    shot = ARTIFACTS / "panel.png"
    page.screenshot(path=str(shot))
    from matplotlib.image import imread

    img = imread(shot)[..., :3]
    w = img.shape[1]
    scene, panel = img[:, : int(w * 0.6)], img[:, int(w * 0.72) :]
    assert scene.std() > 0.02 and panel.std() > 0.02  # the 3-D canvas and the panel both drawn
    assert len(np.unique((scene * 255).astype(int).reshape(-1, 3), axis=0)) > 50
    tabs = ("Experiment", "Gains", "Network", "Trace", "Sets", "Diagnose", "Live plots")
    for tab in tabs:
        assert page.get_by_role("tab", name=tab).count() == 1
    tops = {tab: page.get_by_role("tab", name=tab).bounding_box()["y"] for tab in tabs[:-1]}
    assert len(set(tops.values())) == 1, f"the control panel's tabs wrap: {tops}"
    page.close()


def test_a_paused_view_stays_put_until_animate_is_ticked(browser, tmp_path):
    """``serve --no-animate``: the box unticked, the carriage still while the rig tracks, and
    moving once a person ticks the box."""
    with running_server(tmp_path, panel_port=free_port(), animate=False) as (base, server):
        panel = app_of(server).state.panel
        page = open_page(browser, f"http://127.0.0.1:{panel.port}")
        box = page.get_by_label("Animate 3-D view")
        box.wait_for(timeout=T)
        assert not box.is_checked()
        start = tuple(panel.scene.carriage.position)
        httpx.post(f"{base}/api/mode", json={"mode": "track", "controller": "nfl"}).raise_for_status()
        wait_state(base, lambda s: abs(s["signals"].get("x", 0.0)) > 1e-3)
        time.sleep(0.5)
        assert tuple(panel.scene.carriage.position) == start, "a paused view moved"
        box.check()
        until(lambda: tuple(panel.scene.carriage.position) != start, what="the carriage to move")
        page.close()


def test_slider_changes_the_gain_on_the_server(browser, served):
    base, url, _ = served
    httpx.patch(f"{base}/api/params", json={"controller": "pid"})
    page = open_page(browser, url)
    page.get_by_role("tab", name="Gains").click()
    slider = page.get_by_role("slider").first
    slider.wait_for(timeout=T)
    until(lambda: slider.get_attribute("aria-valuenow") == "0.01", what="the slider shows kp")
    slider.focus()
    for _ in range(5):
        page.keyboard.press("ArrowRight")
    until(
        lambda: abs(httpx.get(f"{base}/api/params").json()["gains"]["pid"]["kp"] - 0.0105) < 1e-9,
        what="kp to reach 0.0105 on the server (five steps of 1e-4)",
    )
    kp = 0.0105
    field = gain_box(page, "kp [A/rps]")
    until(lambda: abs(float(field.input_value()) - kp) < 1e-9, what="the slider's box to follow")
    page.close()


def test_track_fills_the_rms_display_and_stop_zeroes_the_current(browser, served):
    base, url, _ = served
    httpx.patch(f"{base}/api/params", json={"speed": "10", "controller": "nfl"})
    page = open_page(browser, url)
    page.get_by_role("button", name="Track").click()
    wait_state(base, lambda s: s["mode"] == "track")
    until(
        lambda: display(page, "cycles") not in ("0", "1") and display(page, "mean-rms") != "-",
        timeout_s=60,
        what="the cycle RMS display",
    )
    assert float(display(page, "mean-rms")) == pytest.approx(0.76, rel=0.15)
    rms = charts(page)["tracking: RMS error per cycle (Table 1)"]  # the history, as in Table 1
    assert rms["n"] >= 2 and rms["data_y_max"] == pytest.approx(0.76, rel=0.15)
    page.get_by_role("button", name="STOP").click()
    st = wait_state(base, lambda s: s["mode"] == "idle")
    assert st["signals"]["u"] == 0.0
    until(lambda: display(page, "mode") == "idle", what="the display to show idle")
    page.close()


def test_capture_from_the_page_downloads_and_views(browser, served):
    base, url, tmp = served
    httpx.post(f"{base}/api/mode", json={"mode": "track", "controller": "nfl"})
    page = open_page(browser, url)
    page.get_by_role("tab", name="Trace").click()
    length = page.get_by_label("Length [s]")
    length.fill("0.5")
    length.press("Tab")
    until(lambda: app_of_value(page, "Length [s]") == "0.5", what="the length field")
    time.sleep(0.5)
    page.get_by_role("button", name="Arm capture").click()
    st = wait_state(base, lambda s: any(c["state"] == "done" for c in s["captures"]), timeout_s=60)
    name = st["captures"][0]["recording"]
    page.get_by_role("button", name="Refresh list").click()
    time.sleep(1.0)
    with page.expect_download(timeout=T) as dl:
        page.get_by_role("button", name="Download MCAP").click()
    saved = tmp / "downloaded.mcap"
    dl.value.save_as(saved)
    assert dl.value.suggested_filename == name
    from exportcheck import check_mat, check_mf4
    from mcapcheck import check_structure

    from stribeck.core.recording.mcap_read import read_recording

    check_structure(saved)
    rec = read_recording(saved)
    assert len(rec.trace) == 5000
    for fmt, label, check in (("mf4", "MF4 (ASAM MDF 4)", check_mf4), ("mat", "MAT (MATLAB)", check_mat)):
        with page.expect_download(timeout=T) as dl:
            page.get_by_role("button", name=f"Download {label}").click()
        assert dl.value.suggested_filename == f"{name[:-5]}.{fmt}"
        dl.value.save_as(tmp / f"downloaded.{fmt}")
        check(tmp / f"downloaded.{fmt}", rec)
    page.get_by_role("button", name="Open in viewer").click()
    page.get_by_text("recording viewer").wait_for(timeout=T)
    page.close()


def app_of_value(page, label: str) -> str:
    return page.get_by_label(label).input_value()


def test_two_pages_see_each_others_changes(browser, served):
    base, url, _ = served
    a, b = open_page(browser, url), open_page(browser, url)
    for p in (a, b):
        p.bring_to_front()  # a page in the background gets no animation frames: its tab never reads as stable
        p.get_by_role("tab", name="Gains").click()
    a.bring_to_front()  # where the person types
    field_a = gain_box(a, "kv [1/s]")
    field_a.fill("432")
    field_a.press("Enter")
    until(lambda: httpx.get(f"{base}/api/params").json()["gains"]["nfl"]["kv"] == 432.0, what="kv on the server")
    until(lambda: gain_box(b, "kv [1/s]").input_value() == "432", what="the other page to show kv")
    a.close()
    b.close()


def test_out_of_range_value_is_refused_visibly(browser, served):
    base, url, _ = served
    page = open_page(browser, url)
    page.get_by_role("tab", name="Gains").click()
    field = gain_box(page, "kv [1/s]")
    field.fill("123456")
    field.press("Enter")
    page.get_by_text("Refused").first.wait_for(timeout=T)
    # beside the field too, not only in viser's global corner
    page.get_by_text("refused: nfl kv = 123456 is outside [0, 100000]; kept 500").wait_for(timeout=T)
    time.sleep(0.5)
    assert httpx.get(f"{base}/api/params").json()["gains"]["nfl"]["kv"] == 500.0
    until(lambda: gain_box(page, "kv [1/s]").input_value() == "500", what="the field to be reset")
    page.close()


def test_rig_is_switched_from_the_page(browser, served):
    base, url, _ = served
    page = open_page(browser, url)
    page.get_by_text("Rig", exact=True).first.click()  # the folder starts closed
    # viser's text field names an id its input does not carry: find it after its label
    field = page.locator("xpath=//label[normalize-space()='Effects']/following::input[1]")
    field.fill("cogging:amplitude_A=0.02; backlash")
    field.press("Enter")
    page.get_by_role("button", name="Apply rig").click()
    want = {
        "fidelity": "standin",
        "effects": {"cogging": {"amplitude_A": 0.02, "per_rev": 8, "phase_rad": 0.0}, "backlash": {"gap_rev": 0.02}},
    }
    until(lambda: httpx.get(f"{base}/api/params").json()["rig"] == want, what="the rig on the server")
    page.get_by_text("effects: cogging, backlash").first.wait_for(timeout=T)
    field.fill("gremlins")
    field.press("Enter")
    page.get_by_role("button", name="Apply rig").click()
    page.get_by_text("unknown effect").first.wait_for(timeout=T)
    assert httpx.get(f"{base}/api/params").json()["rig"] == want
    page.close()


def test_diagnose_upload_names_are_made_safe():
    from stribeck.core.recording.store import safe_upload_name

    assert safe_upload_name("gap probe (1).csv") == "gapprobe1.csv"
    assert safe_upload_name("Run_2.CSV") == "Run_2.csv"
    for bad in ("../evil.csv", "a/b.csv", "a\\b.csv", "notes.txt", ".csv", "", "é.csv"):
        with pytest.raises(ValueError):
            safe_upload_name(bad)


def _stand_in_recording(folder: Path) -> bytes:
    from stribeck.core.recording.csv_io import write_csv
    from stribeck.core.recording.record import record
    from stribeck.core.standin import Standin, make_effect

    tr = record("gap-probe", Standin.unit((make_effect("cogging"),), seed=3), seed=3)
    folder.mkdir(parents=True, exist_ok=True)
    write_csv(tr, folder / "cogging.csv", tr.meta)
    return (folder / "cogging.csv").read_bytes()


def test_diagnose_tab_finds_cogging_and_applies_it_to_the_rig(browser, served):
    base, url, tmp = served
    data = _stand_in_recording(tmp / "recordings")
    page = open_page(browser, url)
    page.get_by_role("tab", name="Diagnose").click()
    _upload(page, tmp, data)
    elapsed = _run_diagnosis(page)
    _check_report(page)
    _apply_and_compensate(page, base)
    print(f"diagnosis in the page: {elapsed:.1f} s")
    page.close()


def _upload(page, tmp, data: bytes) -> None:
    """The recording in the dropdown; an upload of a file that is not a recording refused, one of
    a recording saved (its name made safe) and selected."""
    page.get_by_role("button", name="Refresh recordings").click()
    chosen = page.locator("xpath=//label[normalize-space()='Diagnose recording']/following::input[1]")
    until(lambda: chosen.input_value() == "cogging.csv", what="the recording in the dropdown")
    upload = page.locator("input[type=file]")
    upload.set_input_files(files=[{"name": "notes.txt", "mimeType": "text/plain", "buffer": b"t,u\n"}])
    page.get_by_text("only .csv, .mcap, .mf4, .mat files can be uploaded").first.wait_for(timeout=T)
    upload.set_input_files(files=[{"name": "gap probe.csv", "mimeType": "text/csv", "buffer": data}])
    until(lambda: chosen.input_value() == "gapprobe.csv", what="the upload to be saved and selected")
    assert (tmp / "recordings" / "gapprobe.csv").read_bytes() == data


def _run_diagnosis(page) -> float:
    """Run it (a second click while it runs is refused) until the report shows; the wall time [s]."""
    t0 = time.monotonic()
    page.get_by_role("button", name="Run diagnosis").click()
    page.get_by_text("diagnosis of gapprobe.csv:").first.wait_for(timeout=T)
    page.get_by_role("button", name="Run diagnosis").click()
    page.get_by_text("already running").first.wait_for(timeout=T)
    page.get_by_text("top effect: cogging").first.wait_for(timeout=180_000)
    elapsed = time.monotonic() - t0
    page.get_by_text("closed-loop velocity NRMSE").first.wait_for(timeout=T)
    page.get_by_text("current residual").first.wait_for(timeout=T)
    page.get_by_text("from the click").first.wait_for(timeout=T)  # the wall time the user waited
    return elapsed


def _check_report(page) -> None:
    """The report's figures drawn, the ranking's numbers short, the residual plot signed."""
    figs = page.locator("figure img[src^='data:image/png;base64,']")  # the report's own PNG files
    until(lambda: figs.count() >= 1, what="the report's figures")
    until(lambda: figs.first.evaluate("i => i.complete && i.naturalWidth > 100"), what="a figure drawn")
    page.get_by_text("Report figures").first.click()  # the folder opens
    figs.first.scroll_into_view_if_needed()
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "diagnose-figures.png"))
    page.get_by_text("Report figures").first.click()
    ranking = page.locator("xpath=//b[normalize-space()='Ranking']/following::table[1]")
    shrinks = [r.split("\t")[3] for r in ranking.inner_text().splitlines()[1:]]
    assert shrinks and all(re.fullmatch(r"< -10|-?[0-9.]+(e[-+][0-9]+)?", x) for x in shrinks), shrinks
    assert all(len(x.lstrip("-").replace(".", "").lstrip("0")) <= 3 for x in shrinks if x != "< -10"), shrinks
    held = [r.split("\t")[4] for r in ranking.inner_text().splitlines()[1:]]  # against the held refit
    assert "-" in held and any(x != "-" for x in held), held
    residual = charts(page)["current residual (moving samples)"]
    assert any(v.startswith(("-", "\u2212")) for v in residual["y_labels"]), residual["y_labels"]
    ARTIFACTS.mkdir(exist_ok=True)
    page.get_by_text("Where the gap lies").first.scroll_into_view_if_needed()
    page.screenshot(path=str(ARTIFACTS / "diagnose.png"))
    page.get_by_text("closed loop: velocity").first.scroll_into_view_if_needed()
    time.sleep(1.0)
    page.screenshot(path=str(ARTIFACTS / "diagnose-plots.png"))


def _apply_and_compensate(page, base: str) -> None:
    """The found effect applied to the simulated rig, then compensated (nfl_informed) and tracked."""
    page.get_by_role("button", name="Apply found effects to the simulated rig").click()
    rig = until(
        lambda: (r := httpx.get(f"{base}/api/params").json()["rig"]).get("effects") and r,
        what="the found effect on the rig",
    )
    assert rig["fidelity"] == "standin" and set(rig["effects"]) == {"cogging"}
    assert rig["effects"]["cogging"]["per_rev"] == 8
    assert rig["effects"]["cogging"]["amplitude_A"] == pytest.approx(0.02, rel=0.25)
    page.get_by_text("rig: standin - effects: cogging").first.wait_for(timeout=T)  # in the header
    page.get_by_role("tab", name="Experiment").click()
    page.get_by_text("Rig", exact=True).first.click()
    page.get_by_text("effects: cogging").first.wait_for(timeout=T)
    # one click more: the controller knows it (nfl_informed, the ripple fed forward) and tracks
    page.get_by_role("tab", name="Diagnose").click()
    page.get_by_role("button", name="Compensate in the controller (nfl_informed) and track").click()
    running = page.locator("[data-display='running-now']")
    until(lambda: running.inner_text() == "nfl_informed", what="nfl_informed tracking")
    st = httpx.get(f"{base}/api/state").json()
    assert st["mode"] == "track" and "cogging" in st["informed"]["feed_forward"], st["informed"]
