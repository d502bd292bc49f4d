"""Each button does what its label says: a gains preset sets gains only (the weights have a
button of their own), the tracks it leaves go back to their default span, and the Sets
tab's comparison follows a Load."""

import httpx
from pagekit import T, open_page, until

from stribeck.core.network.model import PAPER_WEIGHTS
from stribeck.core.params import GAIN_SETS
from stribeck.web.tabs.gains import SLIDER_MAX


def params(base: str) -> dict:
    return httpx.get(f"{base}/api/params").json()


def test_a_gains_preset_sets_gains_only_and_its_tracks_shrink_back(browser, served):
    base, url, _ = served
    page = open_page(browser, url)
    w2 = [0.01, 0.002, 0.03]
    httpx.patch(f"{base}/api/params", json={"gains": {"nfl": {"kv": 7000.0}}, "network": {"W2": w2}}).raise_for_status()
    page.get_by_role("tab", name="Gains").click()
    track = page.get_by_role("slider", name="kv [1/s] track")
    until(lambda: track.get_attribute("aria-valuemax") == "10000", what="the kv track grown to hold 7000")
    page.get_by_role("button", name="paper-exp gains").click()
    exp = GAIN_SETS["exp"]["nfl"]
    until(lambda: params(base)["gains"]["nfl"]["kv"] == exp.kv, what="paper-exp's kv")
    assert params(base)["network"]["W2"] == w2, "a gains preset changed the weights"
    until(
        lambda: float(track.get_attribute("aria-valuemax")) == SLIDER_MAX["nfl", "kv"], what="the track's default end"
    )
    assert float(track.get_attribute("aria-valuenow")) == exp.kv
    page.get_by_role("button", name="Paper's network weights").click()
    until(lambda: params(base)["network"]["W2"] == PAPER_WEIGHTS.W2.tolist(), what="the paper's W2")
    assert params(base)["gains"]["nfl"]["kv"] == exp.kv
    page.close()


def test_the_sets_comparison_follows_a_load(browser, served):
    base, url, _ = served
    page = open_page(browser, url)
    httpx.patch(f"{base}/api/params", json={"gains": {"nfl": {"kp": 1500.0}}}).raise_for_status()
    page.get_by_role("tab", name="Sets").click()
    page.get_by_role("button", name="Compare with current").click()
    page.get_by_text("gains.nfl.kp").first.wait_for(timeout=T)
    page.get_by_role("button", name="Load", exact=True).click()
    page.get_by_text("no difference from paper-sim").wait_for(timeout=T)
    assert page.get_by_text("gains.nfl.kp").count() == 0
    page.close()


def test_the_open_loop_current_says_what_it_needs(browser, served):
    base, url, _ = served
    page = open_page(browser, url)
    needs = page.locator("[data-display='u-ref-needs']")
    until(lambda: needs.count() and "(now: idle" in needs.inner_text(), what="idle: the note under the field")
    assert "drives the rig in Track with the controller open_loop" in needs.inner_text()
    httpx.patch(f"{base}/api/params", json={"controller": "open_loop"}).raise_for_status()
    httpx.post(f"{base}/api/mode", json={"mode": "track"}).raise_for_status()
    until(lambda: needs.count() == 0 or not needs.is_visible(), what="the note to go in Track with open_loop")
    page.close()


UNNAMED_INPUTS_JS = """() => Array.from(document.querySelectorAll('input:not([type=hidden]), textarea, [role=slider]'))
  .filter((e) => e.offsetParent !== null && !e.getAttribute('aria-label') && !e.labels?.length)
  .map((e) => e.outerHTML.slice(0, 120))"""


def test_every_input_has_an_accessible_name(browser, served):
    _, url, _ = served
    page = open_page(browser, url)
    for tab in ("Experiment", "Gains", "Network", "Trace", "Sets", "Diagnose", "Sweeps"):
        page.get_by_role("tab", name=tab).click()
        until(lambda: page.evaluate(UNNAMED_INPUTS_JS) == [], what=f"every input on {tab} named")
    page.get_by_role("tab", name="Trace").click()
    label = page.get_by_role("textbox", name="Label", exact=True)
    assert label.input_value() == "panel"
    assert page.get_by_role("textbox", name="Length [s]").input_value() == "6"  # two paper cycles
    page.close()
