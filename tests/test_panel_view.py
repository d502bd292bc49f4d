"""What an engineer must see wherever the page is: STOP and a trip (banner, Acknowledge)
from the end of the longest tab, and all four live plots at the common window sizes."""

import httpx
import pytest
from pagekit import T, open_page, until
from serverutil import wait_state

SAFETY = "[data-dock-leaf]:has([data-panel='safety'])"
"""the safety panel (stribeck.web.safety) in viser's dock"""
BANDS_JS = """() => Object.values(window.__viserTestpoints.uplots)
  .filter(({chart}) => chart.series.at(-1).label === 'tripped')
  .map(({chart}) => Math.max(...chart.data.at(-1)))"""
"""the highest value of each live plot's trip band: 1 where it is drawn"""


def in_view(page, locator) -> bool:
    """``locator`` shown and wholly inside the window."""
    box = locator.bounding_box()
    vp = page.viewport_size
    return (
        locator.is_visible()
        and box is not None
        and box["x"] >= 0
        and box["y"] >= 0
        and box["x"] + box["width"] <= vp["width"]
        and box["y"] + box["height"] <= vp["height"]
    )


def scroll_control_panel_to_end(page) -> bool:
    """The control panel's scroll area (the one around the tabs) at its very end; whether
    the safety panel lies outside it (so no scroll of it can move STOP)."""
    return page.evaluate(
        """() => {
      const tab = [...document.querySelectorAll('[role=tab]')].find(t => t.innerText.trim() === 'Diagnose');
      const area = tab.closest('.mantine-ScrollArea-viewport');
      area.scrollTop = area.scrollHeight;
      return !area.querySelector("[data-panel='safety']");
    }"""
    )


def test_stop_and_the_trip_are_in_view_from_the_end_of_the_diagnose_tab(browser, served):
    base, url, _ = served
    page = open_page(browser, url)
    page.get_by_role("tab", name="Diagnose").click()
    page.get_by_role("button", name="Run diagnosis").wait_for(timeout=T)
    assert scroll_control_panel_to_end(page), "STOP and the banner are outside the control panel's scroll"
    run = page.get_by_role("button", name="Compensate in the controller (nfl_informed) and track")
    until(lambda: in_view(page, run), what="the control panel scrolled to the end of the Diagnose tab")

    httpx.patch(f"{base}/api/params", json={"limits": {"overspeed_rps": 2.0}}).raise_for_status()
    httpx.post(f"{base}/api/mode", json={"mode": "track", "controller": "nfl"}).raise_for_status()
    wait_state(base, lambda s: s["trip"] is not None)
    safety = page.locator(SAFETY)
    banner = safety.locator("[data-display='trip']")
    banner.wait_for(timeout=T)
    assert "TRIP: overspeed" in banner.inner_text()
    stop = safety.get_by_role("button", name="STOP")
    ack = safety.get_by_role("button", name="Acknowledge trip")
    ack.wait_for(timeout=T)
    for what, loc in (("banner", banner), ("STOP", stop), ("Acknowledge", ack)):
        assert in_view(page, loc), f"the {what} is out of view"
    assert in_view(page, run), "the trip did not move the scrolled control panel"
    # the plots show it too: a band of 1 since the trip, in every live plot
    until(lambda: page.evaluate(BANDS_JS) == [1, 1, 1], what="the trip band in the three live plots")

    ack.click()
    wait_state(base, lambda s: s["trip"] is None)
    until(lambda: banner.count() == 0, what="the banner to go")
    assert safety.locator("[data-display='no-trip']").is_visible()

    httpx.patch(f"{base}/api/params", json={"limits": {"overspeed_rps": 30.0}}).raise_for_status()
    httpx.post(f"{base}/api/mode", json={"mode": "track", "controller": "nfl"}).raise_for_status()
    wait_state(base, lambda s: s["mode"] == "track")
    assert in_view(page, stop)
    stop.click()
    st = wait_state(base, lambda s: s["mode"] == "idle")
    assert st["trip"] is None and st["signals"]["u"] == 0.0
    page.close()


@pytest.mark.parametrize("size", [(1280, 720), (1920, 1080)])
def test_the_four_live_plots_and_stop_fit_the_window(browser, served, size):
    _, url, _ = served
    page = open_page(browser, url)
    page.set_viewport_size({"width": size[0], "height": size[1]})
    plots = page.locator(".uplot-container")
    until(lambda: plots.count() >= 4, what="the live plots")

    def all_in_view():
        live = [plots.nth(i) for i in range(plots.count()) if plots.nth(i).is_visible()]
        return len(live) == 4 and all(in_view(page, p) for p in live)

    until(all_in_view, timeout_s=15, what=f"four live plots inside {size}")
    assert in_view(page, page.locator(SAFETY).get_by_role("button", name="STOP"))
    stop = page.locator(SAFETY).get_by_role("button", name="STOP")
    for tab in ("Gains", "Diagnose", "Sweeps"):
        page.get_by_role("tab", name=tab).click()
        until(lambda: in_view(page, stop), timeout_s=10, what=f"STOP in view on {tab}")  # once the tab is laid out
    page.close()
