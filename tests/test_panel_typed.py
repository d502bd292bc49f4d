"""Every numeric field applies exactly the number typed, once, and only when the text is
complete: typed key by key at 80 ms and at 10 ms, or pasted, into each kind of field (a
gain with its track, a live value without one, a weight, a form field a button reads)."""

import math
import re

import httpx
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pagekit import T, gain_box, open_page, until

from stribeck.server.commands import U_REF_LIMIT_A, W2_LIMIT
from stribeck.web.numbers import read_number

HOW = st.sampled_from(["keys80", "keys10", "paste"])
FIELD = "xpath=//label[normalize-space()='{}']/following::input[not(@type='hidden')][1]"


@pytest.fixture(scope="module")
def rig(browser, tmp_path_factory):
    """One server and one page for the module's examples: (API base URL, page)."""
    from serverutil import app_of, running_server

    from stribeck.bench.subprocess_server import free_port

    with running_server(tmp_path_factory.mktemp("typed"), panel_port=free_port()) as (base, server):
        page = open_page(browser, f"http://127.0.0.1:{app_of(server).state.panel.port}")
        yield base, page
        page.close()


def params(base: str) -> dict:
    return httpx.get(f"{base}/api/params").json()


def panel_changes(base: str, name: str, since_s: float) -> list:
    """The new values of ``name`` that the panel set after the simulated time ``since_s``."""
    events = httpx.get(f"{base}/api/state").json()["events"]
    return [
        c["new"]
        for e in events
        if e["kind"] == "params" and e.get("who") == "panel" and e["t_s"] > since_s
        for c in e["changes"]
        if c["name"] == name
    ]


def sim_time(base: str) -> float:
    return httpx.get(f"{base}/api/state").json()["sim_time_s"]


def enter(page, box, text: str, how: str) -> None:
    """``text`` into ``box`` as a person does: key by key then Enter or Tab, or pasted."""
    box.click()
    page.keyboard.press("Control+A")
    if how == "paste":
        box.fill(text)
        return
    delay = {"keys80": 80, "keys10": 10}[how]
    page.keyboard.type(text, delay=delay)
    page.keyboard.press("Enter" if delay == 80 else "Tab")


def decimals(lo: float, hi: float):
    return st.builds(lambda v, places: f"{v:.{places}f}", st.floats(lo, hi, allow_nan=False), st.integers(1, 4))


def texts(lo: float, hi: float):
    """What people type: integers, decimals of 1-4 places, exponents, values beyond the
    track and the range, negative ones, and text that is no number."""
    return st.one_of(
        st.integers(math.ceil(lo), math.floor(hi)).map(str),
        decimals(lo, hi),
        st.builds(lambda m, e: f"{m}e{e}", st.integers(1, 9), st.integers(-3, 2)),
        decimals(-10.0, -0.1),
        st.floats(hi, 10 * hi + 1).map(lambda v: f"{v:.2f}"),
        st.sampled_from(["abc", "1.2.3", "37,5", "--1", "4.5x", "1e", "-"]),
    )


def expected(text: str, lo: float, hi: float) -> float | None:
    """The value the server must hold after ``text``, by Python's own float(); None: refused."""
    if not re.fullmatch(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?", text):
        return None
    v = float(text)
    return v if lo <= v <= hi else None


def check_entry(base, page, box, text, how, read, name, lo, hi, pick=lambda v: v):
    """Enter ``text``; then the server holds what float() makes of it (one change, from the
    panel, equal to it) or, where it is no number or out of range, its value as before and
    the field says why."""
    before, t0 = read(), sim_time(base)
    enter(page, box, text, how)
    want = expected(text, lo, hi)
    assert (read_number(text).value is not None and lo <= read_number(text).value <= hi) == (want is not None)
    if want is None:
        note = "nothing sent" if read_number(text).incomplete else "refused:"
        page.get_by_text(note).first.wait_for(timeout=T)
        assert read() == before, f"{text!r} changed {name}"
        assert panel_changes(base, name, t0) == []
        page.keyboard.press("Control+A")
        box.fill(str(before))  # back to a clean field for the next example
        until(lambda: page.get_by_text(note).count() == 0 or read() == before, what="the note to go")
        return
    until(lambda: read() == want, what=f"{name} = {want} after {text!r} ({how})")
    until(lambda: read_number(box.input_value()).value == want, what=f"the field to show {want}")
    sent = [pick(v) for v in panel_changes(base, name, t0)]
    assert sent == ([] if want == before else [want]), f"{text!r} ({how}) sent {sent}"


@settings(max_examples=6, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(
    entries=st.lists(
        st.tuples(texts(0.0, 2000.0), st.sampled_from(["keys80", "keys10", "paste"])), min_size=3, max_size=3
    )
)
def test_a_gain_with_its_track_takes_exactly_what_was_typed(rig, entries):
    base, page = rig
    page.get_by_role("tab", name="Gains").click()
    box = gain_box(page, "kv [1/s]")
    track = page.get_by_role("slider", name="kv [1/s] track")
    for text, how in entries:
        check_entry(base, page, box, text, how, lambda: params(base)["gains"]["nfl"]["kv"], "gains.nfl.kv", 0, 1e5)
        kv = params(base)["gains"]["nfl"]["kv"]
        until(lambda kv=kv: float(track.get_attribute("aria-valuenow")) == kv, what=f"the track at {kv}")


@settings(max_examples=5, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(
    entries=st.lists(
        st.tuples(texts(-1.0, 1.0), st.sampled_from(["keys80", "keys10", "paste"])), min_size=3, max_size=3
    )
)
def test_a_live_value_without_a_track_takes_exactly_what_was_typed(rig, entries):
    base, page = rig
    page.get_by_role("tab", name="Experiment").click()
    box = page.locator(FIELD.format("Open-loop current [A]"))
    for text, how in entries:
        check_entry(
            base, page, box, text, how, lambda: params(base)["u_ref_A"], "u_ref_A", -U_REF_LIMIT_A, U_REF_LIMIT_A
        )


def test_a_weight_takes_an_exponent_and_many_digits(rig):
    base, page = rig
    page.get_by_role("tab", name="Network").click()
    box = page.locator(FIELD.format("W2[1] (viscous)"))
    for text, how in (("1.5e-3", "keys80"), ("0.0123", "keys10"), ("-0.25", "paste")):
        read = lambda: params(base)["network"]["W2"][1]  # noqa: E731
        check_entry(base, page, box, text, how, read, "network.W2", -W2_LIMIT, W2_LIMIT, pick=lambda w: w[1])


def test_form_fields_give_the_button_exactly_what_was_typed(rig):
    base, page = rig
    page.get_by_role("tab", name="Trace").click()
    length = page.locator(FIELD.format("Length [s]"))
    enter(page, length, "3.75", "keys80")
    page.get_by_role("button", name="Arm capture").click()
    until(
        lambda: any(c["settings"]["length_s"] == 3.75 for c in httpx.get(f"{base}/api/captures").json()),
        what="a 3.75 s capture",
    )
    enter(page, length, "3,75", "keys10")
    page.get_by_text("use a point as the decimal separator").first.wait_for(timeout=T)
    n = len(httpx.get(f"{base}/api/captures").json())
    page.get_by_role("button", name="Arm capture").click()
    page.get_by_text("Length [s]: '3,75': use a point").first.wait_for(timeout=T)
    assert len(httpx.get(f"{base}/api/captures").json()) == n
