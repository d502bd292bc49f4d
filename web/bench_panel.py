"""The panel's figures for ``stribeck bench-server``: three browsers (headless Debian
chromium, driven by Playwright) with the live plots shown while the NFL tracks at x1: loop
lateness p99, the page's update rate, and the time for a change in one page to show in
another (counted from the end of the input's hold, ``web.inputs.QUIET_S``)."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import httpx
import numpy as np

from server.subprocess_server import CHROMIUM, CHROMIUM_ARGS, serve_process
from web.inputs import QUIET_S

_KV_BOX = "xpath=//label[normalize-space()='kv [1/s]']/following::input[not(@type='hidden')][1]"
"""the number box of the NFL's kv slider"""
TARGETS = {"lateness_p99_ms": 2.0, "page_update_hz": 20.0, "page_to_page_ms": 100.0}

_COUNT_UPDATES = """() => { window.__n = 0; window.__last = null;
  new MutationObserver(() => {
    const el = document.querySelector("[data-display='t [s]']");
    const v = el ? el.textContent : null;
    if (v !== window.__last) { window.__last = v; window.__n += 1; }
  }).observe(document.body, {childList: true, characterData: true, subtree: true}); }"""


def _niced_chromium(folder: Path) -> str:
    """A launcher that runs chromium at the lowest CPU priority: on this one machine the
    browsers stand in for the users' own computers and should not take the server's cores."""
    path = folder / "chromium-nice"
    path.write_text(f'#!/bin/sh\nexec nice -n 19 {CHROMIUM} "$@"\n')
    path.chmod(0o755)
    return str(path)


def _lower_autogroups(user_data_dirs: list[str]) -> int:
    """Put the browsers' scheduling groups at nice 19. Playwright starts each browser in a
    session of its own, and with autogroup scheduling nice orders processes only within a
    group: the `nice -n 19` launcher alone lowers nothing against the server. Returns how
    many of the browsers' processes were lowered (root may write /proc/PID/autogroup)."""
    done = 0
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            cmd = (proc / "cmdline").read_bytes().decode(errors="replace")
            if any(d in cmd for d in user_data_dirs):
                (proc / "autogroup").write_text("19")
                done += 1
        except OSError:
            continue
    return done


def bench_panel(
    n_browsers: int = 3, seconds: float = 10.0, n_changes: int = 10, animate_3d: bool = False, nice: bool = True
) -> dict:
    from playwright.sync_api import sync_playwright

    executable = _niced_chromium(Path(tempfile.mkdtemp())) if nice else CHROMIUM
    with serve_process(panel=True) as srv:
        base, url = srv.base, srv.panel
        httpx.post(f"{base}/api/mode", json={"mode": "track", "controller": "nfl"})
        with sync_playwright() as p:
            # one browser process each, as three people would have: a background tab of one
            # browser gets no animation frames and would hold its messages back
            dirs = [tempfile.mkdtemp(prefix="stribeck-bench-browser-") for _ in range(n_browsers)]
            ctxs = [
                p.chromium.launch_persistent_context(
                    d,
                    executable_path=executable,
                    args=CHROMIUM_ARGS,
                    viewport={"width": 1400, "height": 900},
                )
                for d in dirs
            ]
            niced = _lower_autogroups(dirs) if nice else 0
            pages = [ctx.new_page() for ctx in ctxs]
            for page in pages:
                page.goto(url)
                page.get_by_text("simulated robot drive with friction").wait_for(timeout=120_000)
            if not animate_3d:
                pages[0].get_by_label("Animate 3-D view").uncheck(timeout=60_000)
            for page in pages:  # the live plots have a panel of their own: make sure they show
                page.get_by_role("tab", name="Live plots").first.wait_for(timeout=60_000)
            for page in pages:
                page.evaluate(_COUNT_UPDATES)
            t0 = time.perf_counter()
            time.sleep(seconds)
            rates = [page.evaluate("() => window.__n") / (time.perf_counter() - t0) for page in pages]
            st = httpx.get(f"{base}/api/state").json()  # lateness over the last 10 s: the plots were live
            lateness = {k: st[k] for k in ("lateness_p50_ms", "lateness_p99_ms", "lateness_max_ms")}
            a, b = pages[0], pages[-1]
            for page in (a, b):
                page.get_by_role("tab", name="Gains").first.click()
            delays = []
            for i in range(n_changes):
                kv = 400.0 + i
                field = a.locator(_KV_BOX)
                field.fill(f"{kv:g}")
                t1 = time.perf_counter() + QUIET_S  # the page holds a value until the input is still
                field.press("Enter")
                target = b.locator(_KV_BOX)
                deadline = t1 + 30
                while target.input_value() != f"{kv:g}":  # each look costs ~2 ms of round trip
                    if time.perf_counter() > deadline:
                        raise RuntimeError(f"kv={kv:g} never showed in the other page")
                delays.append(time.perf_counter() - t1)
                time.sleep(0.3)  # let both pages settle: one edit at a time, as a person makes them
            for ctx in ctxs:
                ctx.close()
    d = np.array(delays) * 1e3
    out = {
        "browsers": n_browsers,
        "animate_3d": animate_3d,
        "browsers_niced": nice,
        "browser_processes_at_autogroup_nice_19": niced,
        **lateness,
        "page_update_hz": float(np.mean(rates)),
        "page_update_hz_min": float(np.min(rates)),
        "page_to_page_p50_ms": float(np.percentile(d, 50)),
        "page_to_page_max_ms": float(d.max()),
        "targets": TARGETS,
    }
    out["meets_targets"] = bool(
        out["lateness_p99_ms"] < TARGETS["lateness_p99_ms"]
        and out["page_update_hz_min"] >= TARGETS["page_update_hz"]
        and out["page_to_page_p50_ms"] < TARGETS["page_to_page_ms"]
    )
    return out


def format_bench_panel(d: dict) -> str:
    view = "3-D view animated" if d["animate_3d"] else "3-D view paused"
    view += (
        f", browsers' groups at nice 19 ({d['browser_processes_at_autogroup_nice_19']} processes)"
        if d["browsers_niced"]
        else ", browsers at normal priority"
    )
    lat = f"p50 {d['lateness_p50_ms']:.2f} / p99 {d['lateness_p99_ms']:.2f} / max {d['lateness_max_ms']:.1f} ms"
    upd = f"{d['page_update_hz']:.1f} Hz (slowest {d['page_update_hz_min']:.1f})"
    p2p = f"{d['page_to_page_p50_ms']:.0f} ms (p50, max {d['page_to_page_max_ms']:.0f})"
    return (
        f"panel, {d['browsers']} browsers with the live plots at x1 ({view}): loop lateness {lat}; page updates {upd}; "
        f"a change in one page shows in another {p2p} after the {QUIET_S:g} s input hold; "
        f"targets met: {d['meets_targets']}"
    )
