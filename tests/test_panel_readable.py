"""The panel shows what applies and says it plainly: only the reference's and the
trigger's own fields, the friction curve before any identification, weights to their
significant digits, progress and results in words, the overlay off until chosen."""

import math
import time

import httpx
import numpy as np
from pagekit import T, charts, open_page, until


def choose(page, label: str, option: str) -> None:
    """Pick ``option`` in viser's dropdown ``label`` (a Mantine select)."""
    page.locator(f"xpath=//label[normalize-space()='{label}']/following::input[1]").click()
    page.get_by_role("option", name=option, exact=True).click()


def shown(page, label: str) -> bool:
    loc = page.get_by_text(label, exact=True)
    return loc.count() > 0 and loc.first.is_visible()


def test_only_the_fields_that_apply_show(browser, served):
    _, url, _ = served
    page = open_page(browser, url)
    page.get_by_text("Reference", exact=True).first.wait_for(timeout=T)
    assert not shown(page, "Amplitude [rps]") and not shown(page, "Value [rps]")
    choose(page, "Reference", "sine")
    until(lambda: shown(page, "Amplitude [rps]") and shown(page, "Frequency [rad/s]"), what="the sine's fields")
    assert not shown(page, "Value [rps]") and not shown(page, "Step at [s]")
    choose(page, "Reference", "step")
    until(lambda: shown(page, "Value [rps]") and shown(page, "Step at [s]"), what="the step's fields")
    assert not shown(page, "Amplitude [rps]")
    page.get_by_role("tab", name="Trace").click()
    page.get_by_text("Trigger", exact=True).first.wait_for(timeout=T)
    assert not shown(page, "Level signal") and not shown(page, "Mode to")
    assert shown(page, "theta_ref")  # every signal the API can capture
    choose(page, "Trigger", "level")
    until(lambda: shown(page, "Level signal") and shown(page, "Edge"), what="the level trigger's fields")
    assert not shown(page, "Mode to")
    choose(page, "Trigger", "mode")
    until(lambda: shown(page, "Mode to") and not shown(page, "Level signal"), what="the mode trigger's field")
    page.close()


def test_network_tab_draws_the_curve_and_reads_small_weights(browser, served):
    base, url, _ = served
    page = open_page(browser, url)
    page.get_by_role("tab", name="Network").click()
    title = "friction curve F_hat(omega) (Fig. 5)"

    def drawn():
        c = charts(page).get(title)
        return c and c["n"] > 100 and math.isfinite(c["y_min"] or math.nan) and c["y_min"] <= c["data_y_min"]

    until(drawn, what="the paper weights' friction curve without an identification")
    c = charts(page)[title]
    assert c["data_y_max"] > 0.05 and len(c["y_labels"]) >= 3  # about F_C + F_S on each side
    net = httpx.get(f"{base}/api/params").json()["network"]
    w1 = net["W1"]
    w1[1][0] = 8.87e-5
    httpx.patch(f"{base}/api/params", json={"network": {"W1": w1}}).raise_for_status()
    field = page.locator("xpath=//label[normalize-space()='W1[1][0]']/following::input[1]")
    until(lambda: field.input_value() == "8.87e-05", what="W1[1][0] shown with its digits, exactly")
    until(lambda: "8.87e-05" in page.locator("[data-display='weights']").inner_text(), what="the weights table")
    pruned = page.locator("xpath=//label[normalize-space()='W1[0][1]']/following::input[1]")
    pruned.fill("0.5")  # a pruned weight: said so beside it, not taken silently
    page.get_by_text("refused: W1[0][1] is pruned").wait_for(timeout=T)
    assert httpx.get(f"{base}/api/params").json()["network"]["W1"][0][1] == 0.0
    page.close()


def test_identify_and_train_say_where_they_are_and_what_follows(browser, served):
    base, url, _ = served
    # x10 while the percentage is looked for (27 s of wall time; at max speed the whole
    # identification takes about a second, shorter than a loaded page may take to show it)
    httpx.patch(f"{base}/api/params", json={"speed": "10"}).raise_for_status()
    page = open_page(browser, url)
    ident = page.locator("[data-display='ident']")
    assert "not run" in ident.inner_text(timeout=T)
    page.get_by_role("button", name="Identify").click()
    until(lambda: "% of 270 s simulated" in ident.inner_text(), 60, "the identification's percentage")
    assert "at x10" in ident.inner_text()
    httpx.patch(f"{base}/api/params", json={"speed": "max"}).raise_for_status()
    until(lambda: ident.inner_text() == "done: 136 velocity-current pairs (Train uses them)", 120, "its result")
    page.get_by_role("button", name="Train", exact=True).click()
    training = page.locator("[data-display='training']")
    until(lambda: "not in use until you press Apply trained weights" in training.inner_text(), 120, "training")
    assert "done after" in training.inner_text() and "sum of squared errors" in training.inner_text()
    page.get_by_role("button", name="Apply trained weights").click()
    until(lambda: training.inner_text().endswith("The trained weights are in use."), what="applied")
    page.close()


def test_the_overlay_stays_off_until_chosen_and_the_viewer_explains(browser, served):
    from stribeck.core.recording.mcap_write import TraceWriter

    _, url, tmp = served
    folder = tmp / "recordings"
    folder.mkdir(exist_ok=True)
    t = np.arange(0, 1.0, 1e-3)
    for name, sig in (("b-20261215.mcap", ["omega", "omega_ref"]), ("a-20261215.mcap", ["u"])):
        w = TraceWriter(folder / name, sig, {"reference": {"kind": "paper"}})
        w.write_samples(np.round(t * 1e9).astype(np.int64), {s: 12 * np.sin(2.5 * t) for s in sig})
        w.finish()
    page = open_page(browser, url)
    page.get_by_role("tab", name="Trace").click()
    page.get_by_role("button", name="Refresh list").click()
    rec = page.locator("xpath=//label[normalize-space()='Recording']/following::input[1]")
    other = page.locator("xpath=//label[normalize-space()='Overlay with']/following::input[1]")
    until(lambda: rec.input_value() == "b-20261215.mcap", what="the newest recording chosen")
    time.sleep(0.5)
    assert other.input_value() == "(none)"
    choose(page, "Overlay with", "a-20261215.mcap")
    page.get_by_role("button", name="Open in viewer").click()
    page.get_by_text("no omega and omega_ref in this recording").wait_for(timeout=T)
    page.get_by_text("shorter than one cycle").wait_for(timeout=T)
    page.close()
