"""The panel's controller choice covers nfl_adaptive and lugre: switched to nfl_adaptive live
from the page, the rig adapts and the page shows the weights as adapted; its switch, reset
and settings go through the same validated commands as the API; lugre's presliding test runs
from its folder."""

import httpx
from pagekit import T, gain_box, open_page, until
from serverutil import wait_state

PAPER_W2 = [-0.018, 2.05, 0.11]


def params(base: str) -> dict:
    return httpx.get(f"{base}/api/params").json()


def adapted_text(page) -> str:
    return page.locator("[data-display='adapted-w2']").inner_text(timeout=T)


def test_switching_to_nfl_adaptive_live_adapts_and_shows_it(browser, served):
    base, url, _ = served
    # a unit whose friction differs from the paper's network (one direction 25 % higher), as fast as it runs
    rig = {"fidelity": "standin", "effects": {"direction_asymmetry": {"ratio": 0.25}}}
    httpx.patch(f"{base}/api/params", json={"speed": "max", "rig": rig}).raise_for_status()
    httpx.post(f"{base}/api/mode", json={"mode": "track", "controller": "nfl"}).raise_for_status()
    page = open_page(browser, url)
    page.get_by_label("Controller for Track").click()
    page.get_by_role("option", name="nfl_adaptive", exact=True).click()
    until(lambda: params(base)["controller"] == "nfl_adaptive", what="the page to choose nfl_adaptive")
    st = wait_state(base, lambda s: (s.get("adaptation") or {}).get("updates", 0) > 5000, timeout_s=60)
    assert st["mode"] == "track" and st["params"]["adaptation"]["enabled"] is True
    assert st["adaptation"]["W2_A"] != PAPER_W2
    page.get_by_role("tab", name="Gains").click()
    page.get_by_text("Adaptation (nfl_adaptive)").first.wait_for(timeout=T)
    until(lambda: "updates" in adapted_text(page) and "after 0 updates" not in adapted_text(page), what="updates shown")
    box = gain_box(page, "forgetting lambda [-]")
    until(lambda: box.input_value().startswith("0.99999"), what="lambda shown")
    box.fill("0.9995")
    until(lambda: params(base)["adaptation"]["forgetting"] == 0.9995, what="lambda on the server")
    box.fill("1.5")  # refused by the server's range: nothing changes
    page.get_by_text("refused: forgetting = 1.5").first.wait_for(timeout=T)
    assert params(base)["adaptation"]["forgetting"] == 0.9995
    # the switch off: the weights stay as they are
    page.get_by_label("Adapt", exact=True).click()
    until(lambda: params(base)["adaptation"]["enabled"] is False, what="adaptation off")
    st = httpx.get(f"{base}/api/state").json()
    later = wait_state(base, lambda s: s["sim_time_s"] > st["sim_time_s"] + 1.0, timeout_s=30)
    assert later["mode"] == "track" and later["adaptation"] == st["adaptation"]
    page.get_by_role("button", name="Reset adaptation").click()
    until(lambda: httpx.get(f"{base}/api/state").json()["adaptation"]["W2_A"] == PAPER_W2, what="the reset")
    kinds = [e["kind"] for e in httpx.get(f"{base}/api/state").json()["events"]]
    assert "adaptation_reset" in kinds
    # lugre is a choice too; leaving nfl_adaptive switches adaptation off and hides its folder
    page.get_by_role("tab", name="Experiment").click()
    page.get_by_label("Controller for Track").click()
    page.get_by_role("option", name="lugre", exact=True).click()
    until(lambda: params(base)["controller"] == "lugre", what="lugre chosen")
    page.get_by_role("tab", name="Gains").click()
    page.get_by_text("sigma0 [A/rev]").first.wait_for(timeout=T)
    assert params(base)["adaptation"]["enabled"] is False
    # its presliding test from the page: none on this Karnopp unit, bristles on one with them
    button = page.get_by_role("button", name="Identify bristles (presliding test)")
    button.click()
    page.get_by_text("no presliding").first.wait_for(timeout=T)
    rig = {"fidelity": "standin", "effects": {"dynamic_friction": {"sigma0_A_per_rev": 60.0}}}
    httpx.patch(f"{base}/api/params", json={"rig": rig}).raise_for_status()
    button.click()
    page.get_by_text("set in the gains above").first.wait_for(timeout=T)
    sigma0 = params(base)["gains"]["lugre"]["sigma0"]
    assert 48.0 < sigma0 < 72.0
    box = gain_box(page, "sigma0 [A/rev]")
    until(lambda: abs(float(box.input_value()) - sigma0) < 0.1, what="the test's sigma0 shown")
    httpx.post(f"{base}/api/stop").raise_for_status()
    page.close()
