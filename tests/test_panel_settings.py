"""The page never changes a setting by itself, and never hides what the rig does: a value
beyond a slider's track stays as typed, a refusal shows beside its field, the live plots
follow the simulated time, a trip shows in the header until acknowledged, and the header
says which controller runs now and which one Track will run."""

import itertools
import time

import httpx
import pytest
from pagekit import T, charts, gain_box, open_page, until
from serverutil import wait_state

from stribeck.web.liveinput import DRAG_QUIET_S


def panel_changes(base: str, name: str) -> list:
    """(old, new) of every change of ``name`` the panel made, from the event log."""
    events = httpx.get(f"{base}/api/state").json()["events"]
    return [
        (c["old"], c["new"])
        for e in events
        if e["kind"] == "params" and e.get("who") == "panel"
        for c in e["changes"]
        if c["name"] == name
    ]


def kp(base: str) -> float:
    return httpx.get(f"{base}/api/params").json()["gains"]["nfl"]["kp"]


def test_a_value_beyond_the_track_is_kept_as_typed(browser, served):
    base, url, _ = served
    page = open_page(browser, url)
    page.get_by_role("tab", name="Gains").click()
    box = gain_box(page, "kp [1/s^2]")
    until(lambda: box.input_value() == "1000", what="the slider's box to show kp")
    box.fill("7000")  # the track ends at 5000
    until(lambda: kp(base) == 7000.0, what="kp = 7000 on the server")
    page.get_by_role("tab", name="Network").click()  # the box loses focus: the browser clamps to its track
    time.sleep(5.0)  # a few sync periods, as the user saw it
    page.get_by_role("tab", name="Gains").click()
    assert kp(base) == 7000.0
    assert panel_changes(base, "gains.nfl.kp") == [(1000.0, 7000.0)]
    until(lambda: box.input_value() == "7000", what="the box to show 7000")
    # the track grew to hold it (its end mark)
    page.get_by_text("10000", exact=True).first.wait_for(timeout=T)

    # beyond the track, set over the API: the page shows it and writes nothing back
    httpx.patch(f"{base}/api/params", json={"gains": {"nfl": {"kp": 99999.0}}}).raise_for_status()
    until(lambda: box.input_value() == "99999", what="the box to show 99999")
    time.sleep(3.0)
    assert kp(base) == 99999.0
    assert panel_changes(base, "gains.nfl.kp") == [(1000.0, 7000.0)]

    # refused below the server's range: the line under the field, and no clamp sent on blur
    box.fill("-5")
    page.get_by_text("refused: nfl kp = -5 is outside [0, 1e+06]; kept 99999").wait_for(timeout=T)
    page.get_by_role("tab", name="Network").click()
    time.sleep(3.0)
    assert kp(base) == 99999.0
    assert panel_changes(base, "gains.nfl.kp") == [(1000.0, 7000.0)]
    page.get_by_role("tab", name="Gains").click()
    box.fill("1500")  # the next valid value clears the line
    until(lambda: kp(base) == 1500.0, what="kp = 1500")
    until(lambda: page.get_by_text("refused: nfl kp").count() == 0, what="the refusal line to go")
    page.close()


def test_typing_and_dragging_reach_the_rig_as_few_values(browser, served):
    base, url, _ = served
    page = open_page(browser, url)
    page.get_by_role("tab", name="Gains").click()
    box = gain_box(page, "kv [1/s]")
    until(lambda: box.input_value() == "500", what="kv shown")
    box.fill("")
    box.press_sequentially("64", delay=40)  # keystroke by keystroke: 6, then 64
    until(lambda: httpx.get(f"{base}/api/params").json()["gains"]["nfl"]["kv"] == 64.0, what="kv = 64")
    slider = page.get_by_role("slider").nth(1)
    # as a person does, drag once the track shows the typed value: the panel moves it there
    # after the commit, and a drag begun before would be overwritten on a loaded machine
    until(lambda: slider.get_attribute("aria-valuenow") == "64", what="the track to show 64")
    slider.focus()
    t0 = time.monotonic()
    for _ in range(30):  # a fast drag: thirty values in well under a second on a quiet machine
        page.keyboard.press("ArrowRight")
    drag_s = time.monotonic() - t0
    until(lambda: httpx.get(f"{base}/api/params").json()["gains"]["nfl"]["kv"] == 94.0, what="kv = 94")
    time.sleep(1.0)
    sent = [new for _, new in panel_changes(base, "gains.nfl.kv")]
    assert sent[0] == 64.0 and sent[-1] == 94.0
    assert 6.0 not in sent, "a keystroke on the way reached the rig"
    # a value goes once the slider has rested DRAG_QUIET_S: a drag of drag_s can send at most
    # drag_s / DRAG_QUIET_S values on the way, and its last (on a loaded machine the presses are slower)
    most = 2 + int(drag_s / DRAG_QUIET_S)  # with the 64 typed before
    assert len(sent) <= most, f"the drag ({drag_s:.2f} s) sent {len(sent)} values: {sent}"
    page.close()


def test_live_plots_follow_the_simulated_time(browser, served):
    base, url, _ = served
    page = open_page(browser, url)
    httpx.post(f"{base}/api/mode", json={"mode": "track", "controller": "nfl"}).raise_for_status()
    tabs = ["Gains", "Network", "Trace", "Experiment"]
    t_end = page.locator("[data-display='plot-t-end']")
    seen = []
    ticks = 6  # a count, not a wall-clock span: on a slow machine each look at the page takes longer
    for k in range(ticks):
        page.get_by_role("tab", name=tabs[k % len(tabs)]).click()
        if tabs[k % len(tabs)] == "Gains":
            box = gain_box(page, "kv [1/s]")
            box.fill(str(480 + k))
        time.sleep(2.5)
        # the page may draw a newer block between the two reads: the state read on both sides
        sim = httpx.get(f"{base}/api/state").json()["sim_time_s"]
        shown = float(t_end.inner_text(timeout=T))
        sim_after = httpx.get(f"{base}/api/state").json()["sim_time_s"]
        assert sim - 2.0 < shown <= sim_after + 0.1, f"the plots show t = {shown} s at simulated {sim}-{sim_after} s"
        for title in ("velocity", "error omega_ref - omega", "current"):
            c = charts(page)[title]
            assert (c["x_min"], c["x_max"]) == (-5.0, 0.0), c
            assert c["data_x1"] == pytest.approx(0.0, abs=0.02) and c["data_x0"] < -4.5, c
            assert c["y_min"] <= c["data_y_min"] and c["data_y_max"] <= c["y_max"], c
            assert len(c["y_labels"]) >= 3, c
        seen.append(shown)
    # each tick waits 2.5 s of wall time, so at x1 the plots move on by at least that much each time
    assert all(b - a > 1.0 for a, b in itertools.pairwise(seen)), f"the plots did not move on: {seen}"
    assert seen[-1] - seen[0] > 10.0, seen
    assert charts(page)["velocity"]["width"] >= 600, "the live plots are at least 600 px wide"
    page.close()


def test_a_trip_shows_in_the_header_until_acknowledged(browser, served):
    base, url, _ = served
    page = open_page(browser, url)
    page.get_by_role("tab", name="Diagnose").click()
    httpx.patch(f"{base}/api/params", json={"limits": {"overspeed_rps": 2.0}}).raise_for_status()
    httpx.post(f"{base}/api/mode", json={"mode": "track", "controller": "nfl"}).raise_for_status()
    wait_state(base, lambda s: s["trip"] is not None)
    banner = page.locator("[data-display='trip']")
    banner.wait_for(timeout=T)
    assert "TRIP: overspeed" in banner.inner_text()
    color = banner.evaluate("e => getComputedStyle(e).backgroundColor")
    assert color == "rgb(201, 42, 42)"
    assert banner.is_visible()  # seen from the Diagnose tab, above the tabs
    time.sleep(3.0)
    assert banner.is_visible(), "a trip stays shown until acknowledged"
    page.get_by_role("button", name="Acknowledge trip").click()
    wait_state(base, lambda s: s["trip"] is None)
    until(lambda: banner.count() == 0 or not banner.is_visible(), what="the banner to go")
    kinds = [e["kind"] for e in httpx.get(f"{base}/api/state").json()["events"]]
    assert "trip" in kinds and "trip_ack" in kinds
    r = httpx.post(f"{base}/api/trip/ack")
    assert r.status_code == 409 and "no trip" in r.json()["detail"]
    page.close()


def test_the_header_names_what_runs_now_and_what_track_runs(browser, served):
    base, url, _ = served
    page = open_page(browser, url)
    running = page.locator("[data-display='running-now']")
    until(lambda: running.inner_text() == "open_loop", what="idle: open_loop runs now")
    page.get_by_text("for Track:").first.wait_for(timeout=T)
    assert page.get_by_text("Controller for Track").count() == 1
    httpx.post(f"{base}/api/mode", json={"mode": "identify"}).raise_for_status()
    until(lambda: running.inner_text() == "pi", what="identification runs the PI")
    assert "for Track: nfl" in page.locator("[data-display='status']").inner_text()
    httpx.post(f"{base}/api/stop").raise_for_status()
    page.close()


def test_two_quick_weight_edits_from_two_pages_both_land(browser, served):
    base, url, _ = served
    a, b = open_page(browser, url), open_page(browser, url)
    for p in (a, b):
        p.bring_to_front()  # a page in the background gets no animation frames: its tab never reads as stable
        p.get_by_role("tab", name="Network").click()

    def w1_field(page, i, j):
        return page.locator(f"xpath=//label[normalize-space()='W1[{i}][{j}]']/following::input[1]")

    fa, fb = w1_field(a, 0, 0), w1_field(b, 1, 0)  # two weights in use (not pruned)
    fa.wait_for(timeout=T)
    fb.wait_for(timeout=T)
    fa.fill("2.5")
    fb.fill("0.0008")  # within the first edit's hold: each sends its own element
    until(
        lambda: (w := httpx.get(f"{base}/api/params").json()["network"]["W1"])[0][0] == 2.5 and w[1][0] == 0.0008,
        what="both W1 edits on the server",
    )
    time.sleep(1.0)
    w = httpx.get(f"{base}/api/params").json()["network"]["W1"]
    assert w[0][0] == 2.5 and w[1][0] == 0.0008
    assert w[2][1] == pytest.approx(11308.0, rel=1e-3)  # the others kept
    a.close()
    b.close()


def test_a_browser_beyond_max_browsers_is_told_and_gets_in_when_one_leaves(browser, tmp_path):
    from serverutil import app_of, running_server

    from stribeck.bench.subprocess_server import free_port
    from stribeck.web.browsers import refusal_reason

    with running_server(tmp_path, panel_port=free_port(), max_browsers=1) as (_, server):
        url = f"http://127.0.0.1:{app_of(server).state.panel.port}"
        a = open_page(browser, url)
        b = browser.new_page()
        b.goto(url)
        b.bring_to_front()
        b.get_by_text(refusal_reason(1)).wait_for(timeout=T)  # the viser client's "Connection rejected" notice
        assert b.get_by_text("simulated robot drive with friction").count() == 0  # no GUI was replayed to it
        t_a = a.locator("[data-display='t [s]']")
        first = t_a.inner_text()
        until(lambda: t_a.inner_text() != first, what="the first page goes on updating")
        a.close()
        b.bring_to_front()
        b.get_by_text("simulated robot drive with friction").wait_for(timeout=T)  # it tries again each second
        b.close()
