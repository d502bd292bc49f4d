"""Helpers for the browser tests: the page, its inputs and its uPlot charts (the
``browser`` and ``served`` fixtures are in conftest.py)."""

from __future__ import annotations

import time
from pathlib import Path

ARTIFACTS = Path(__file__).resolve().parents[1] / "test-artifacts"
T = 30_000  # ms: generous, the page draws through a software renderer


def open_page(browser, url):
    page = browser.new_page()
    page.goto(url)
    page.get_by_text("simulated robot drive with friction").wait_for(timeout=T)
    return page


def until(fn, timeout_s=30.0, what="condition"):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        v = fn()
        if v:
            return v
        time.sleep(0.2)
    raise AssertionError(f"timed out waiting for {what}")


def gain_box(page, label: str):
    """The number box of a gain's slider (viser's slider takes typed values there)."""
    return page.locator(f"xpath=//label[normalize-space()='{label}']/following::input[not(@type='hidden')][1]")


CHARTS_JS = """() => Object.values((window.__viserTestpoints || {}).uplots || {}).map(({chart}) => {
  const xs = chart.data[0];
  const fin = (a) => Array.from(a).filter(Number.isFinite);
  const ys = chart.data.slice(1).flatMap(fin);
  return {
    title: chart.root.querySelector('.u-title')?.innerText ?? '',
    width: chart.width,
    x_min: chart.scales.x.min, x_max: chart.scales.x.max,
    y_min: chart.scales.y.min, y_max: chart.scales.y.max,
    data_x0: xs[0], data_x1: xs[xs.length - 1], n: xs.length,
    data_y_min: ys.length ? Math.min(...ys) : null, data_y_max: ys.length ? Math.max(...ys) : null,
    y_labels: (chart.axes[1]._values || []).filter((v) => v !== null && v !== ''),
  };
})"""
"""what each uPlot chart on the page draws: its scales, its data's extent, its y tick labels"""


def charts(page) -> dict[str, dict]:
    return {c["title"]: c for c in page.evaluate(CHARTS_JS)}
