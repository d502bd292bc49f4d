"""The panel's figures for ``stribeck bench-server``: browsers (headless Debian chromium, each
its own process, driven by Playwright) with the live plots shown while the NFL tracks at x1.
Phases: three browsers whose scheduling groups are at nice 19 (they stand in for the users'
own machines) with the 3-D view paused, then animated; three at normal share (a crowded lab
PC); one browser. Each reports loop lateness over every block of the phase, page updates per
second in every browser, the server's CPU and the bytes sent per browser, and (first phase)
the time from a value typed in one page to another page showing it, and to the rig running
it. Then, with the three browsers still open, the work a user starts from the page: a CSV
download, the viewer on a recording, a diagnosis job, each with the loop's lateness while it
runs; and speed ``max`` with one browser watching."""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np

from stribeck.bench import procstat
from stribeck.bench.server import Probe, lateness_text, speed_max
from stribeck.bench.subprocess_server import CHROMIUM, CHROMIUM_ARGS, serve_process
from stribeck.web.inputs import QUIET_S

_KV_BOX = "xpath=//label[normalize-space()='kv [1/s]']/following::input[not(@type='hidden')][1]"
"""the text field of the NFL's kv"""
TARGETS = {
    "lateness_p99_ms": 2.0,
    "lateness_max_ms": 10.0,
    "lateness_p99_animated_ms": 5.0,
    "lateness_p99_one_browser_ms": 1.0,
    "page_update_hz": 20.0,
    "page_to_page_p50_ms": 100.0,
    "page_to_page_max_ms": 300.0,
    "speed_max_ratio": 0.5,
}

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


def _browser_pids(user_data_dirs: list[str]) -> list[int]:
    """The chromium processes started with one of these profile folders."""
    out = []
    for proc in Path("/proc").iterdir():
        if proc.name.isdigit():
            try:
                cmd = (proc / "cmdline").read_bytes().decode(errors="replace")
            except OSError:
                continue
            if any(d in cmd for d in user_data_dirs):
                out.append(int(proc.name))
    return out


def _set_autogroups(user_data_dirs: list[str], nice: int) -> int:
    """Put the browsers' scheduling groups at ``nice`` (19: the lowest share). Playwright starts
    each browser in a session of its own, and with autogroup scheduling nice orders processes
    only within a group: the `nice -n 19` launcher alone lowers nothing against the server.
    Returns how many of the browsers' processes were set (root may write /proc/PID/autogroup)."""
    done = 0
    for pid in _browser_pids(user_data_dirs):
        try:
            Path(f"/proc/{pid}/autogroup").write_text(str(nice))
            done += 1
        except OSError:
            continue
    return done


class _Browsers:
    """``n`` browsers on the panel, each its own chromium process, counting the page updates
    (the time display changing) and the bytes their websockets receive."""

    def __init__(self, p, url: str, n: int, nice: bool, animate_3d: bool) -> None:
        executable = _niced_chromium(Path(tempfile.mkdtemp())) if nice else CHROMIUM
        dirs = [tempfile.mkdtemp(prefix="stribeck-bench-browser-") for _ in range(n)]
        self.ctxs = [
            p.chromium.launch_persistent_context(
                d, executable_path=executable, args=CHROMIUM_ARGS, viewport={"width": 1400, "height": 900}
            )
            for d in dirs
        ]
        self.niced = _set_autogroups(dirs, 19) if nice else 0
        self.dirs = dirs
        self.pages = [ctx.new_page() for ctx in self.ctxs]
        self.bytes = [0] * n
        for i, page in enumerate(self.pages):
            page.on("websocket", lambda ws, i=i: ws.on("framereceived", lambda b, i=i: self._count(i, b)))
            page.goto(url)
        for page in self.pages:
            page.get_by_text("simulated robot drive with friction").wait_for(timeout=120_000)
        box = self.pages[0].get_by_label("Animate 3-D view")
        (box.check if animate_3d else box.uncheck)(timeout=60_000)
        for page in self.pages:  # the live plots have a panel of their own: make sure they show
            page.get_by_role("tab", name="Live plots").first.wait_for(timeout=60_000)
        time.sleep(2.0)  # the first burst of a new page's messages is not its steady state
        for page in self.pages:
            page.evaluate(_COUNT_UPDATES)

    def _count(self, i: int, payload) -> None:
        self.bytes[i] += len(payload)

    def counts(self) -> tuple[list[int], list[int]]:
        return [page.evaluate("() => window.__n") for page in self.pages], list(self.bytes)

    def close(self) -> None:
        for ctx in self.ctxs:
            ctx.close()


def _watch(srv, browsers: _Browsers, seconds: float, baseline_cpu: float) -> dict:
    n0, b0 = browsers.counts()
    pids = procstat.tree(os.getpid())  # the browsers' renderers and GPU processes are their own
    pids = [p for p in pids if p in set(_browser_pids(browsers.dirs))]
    c0 = procstat.cpu_s(pids)
    cdp = browsers.pages[-1].context.new_cdp_session(browsers.pages[-1])
    cdp.send("Performance.enable")
    m0 = _page_metrics(cdp)
    with Probe(srv.base, srv.proc.pid) as probe:
        time.sleep(seconds)
        n1, b1 = browsers.counts()
    m1 = _page_metrics(cdp)
    cdp.detach()
    browsers_cpu = 1e3 * (procstat.cpu_s(pids) - c0) / probe.wall_s
    rates = [(b - a) / probe.wall_s for a, b in zip(n0, n1, strict=True)]
    sent = [(b - a) / probe.wall_s for a, b in zip(b0, b1, strict=True)]
    n = len(browsers.pages)
    return {
        "browsers": n,
        "browser_processes_at_autogroup_nice_19": browsers.niced,
        **probe.figures(),
        "page_update_hz_min": float(min(rates)),
        "page_update_hz_mean": float(np.mean(rates)),
        "bytes_per_s_per_browser": float(np.mean(sent)),
        "server_cpu_ms_per_s_per_browser": (probe.cpu_ms_per_s - baseline_cpu) / n,
        "browsers_cpu_ms_per_s": browsers_cpu,
        # what one page's main thread did [ms per s of wall time]: a task in progress (a plot
        # drawn, a batch of messages applied) is what a new message waits behind
        "page_main_thread_ms_per_s": {k: 1e3 * (m1[k] - m0[k]) / probe.wall_s for k in _METRICS},
    }


_METRICS = ("TaskDuration", "ScriptDuration", "LayoutDuration", "RecalcStyleDuration")


def _page_metrics(cdp) -> dict:
    """Chromium's own counters of a page's main thread [s] (the DevTools protocol's Performance domain)."""
    got = {m["name"]: m["value"] for m in cdp.send("Performance.getMetrics")["metrics"]}
    return {k: got[k] for k in _METRICS}


_STAMP_WHEN_SHOWN = """(el, want) => {
    window.__seen = null;
    const poll = setInterval(() => {
        if (el.value === want) { window.__seen = Date.now(); clearInterval(poll); }
    }, 2);
}"""
"""page b looks at its kv box every 2 ms and stamps the moment it shows the value"""


def _page_to_page(base: str, a, b, n_changes: int) -> tuple[list[float], list[float]]:
    """A value typed in page ``a`` (stamped by the page's own clock, which is this machine's):
    the times [s] until page ``b`` shows it, and until the rig runs it (``/api/params`` has it:
    after the input's QUIET_S hold and the command path). viser mirrors an input to every
    page as it is typed, before its callback runs; a value the rig refuses is then put back."""
    for page in (a, b):
        page.get_by_role("tab", name="Gains").first.click()
    shown, applied = [], []
    with httpx.Client() as http:  # one connection: a new client for each look took ~50 ms (its TLS context)
        for i in range(n_changes):
            kv = 400.0 + i
            field = a.locator(_KV_BOX)
            field.evaluate("el => el.addEventListener('input', () => { window.__typed = Date.now(); }, {once: true})")
            # page b stamps the moment its box shows the value by its own clock (this machine's), so
            # the time this script takes to look does not count
            b.locator(_KV_BOX).evaluate(_STAMP_WHEN_SHOWN, f"{kv:g}")
            field.fill(f"{kv:g}")
            field.press("Enter")
            seen = ran = None
            deadline = time.time() + 30
            while seen is None or ran is None:
                if seen is None:
                    seen = b.evaluate("() => window.__seen")
                if ran is None and http.get(f"{base}/api/params").json()["gains"]["nfl"]["kv"] == kv:
                    ran = time.time()
                if time.time() > deadline:
                    raise RuntimeError(f"kv={kv:g} never showed in the other page or never reached the rig")
                time.sleep(0.01)
            seen /= 1e3
            typed = a.evaluate("() => window.__typed") / 1e3
            shown.append(seen - typed)
            applied.append(ran - typed)
            time.sleep(0.3)  # let both pages settle: one edit at a time, as a person makes them
    for page in (a, b):
        page.get_by_role("tab", name="Experiment").first.click()
    return shown, applied


def _during(srv, work) -> dict:
    """The loop's figures while ``work()`` runs, its wall time (``work_s`` [s]) and what it returns."""
    with Probe(srv.base, srv.proc.pid) as probe:
        t0 = time.perf_counter()
        extra = work() or {}
        wall = time.perf_counter() - t0
    return {**probe.figures(), "work_s": wall, **extra}


def _work(srv, page, seconds: float) -> dict:
    """The work a user starts from the page, each with the loop's lateness while it runs."""
    base = srv.base
    out = {}
    cid = httpx.post(
        f"{base}/api/captures", json={"signals": ["omega", "omega_ref", "u", "x"], "length_s": 20, "label": "bench"}
    ).json()["id"]
    deadline = time.perf_counter() + 120
    while (c := httpx.get(f"{base}/api/captures/{cid}").json())["state"] != "done":
        if time.perf_counter() > deadline:
            raise RuntimeError(f"the bench's capture did not finish: {c}")
        time.sleep(0.5)
    page.get_by_role("tab", name="Trace").first.click()
    page.get_by_role("button", name="Refresh list").click()
    time.sleep(1.0)

    def download() -> None:
        with page.expect_download(timeout=120_000):
            page.get_by_role("button", name="Download CSV").click()

    def view() -> None:
        page.get_by_role("button", name="Open in viewer").click()
        page.get_by_text("recording viewer").wait_for(timeout=120_000)

    def diagnose() -> dict:
        job = httpx.post(f"{base}/api/diagnoses", json={"recording": c["recording"]}).json()
        while (j := httpx.get(f"{base}/api/diagnoses/{job['id']}").json())["state"] in ("queued", "running"):
            time.sleep(0.5)
        return {"job": j["state"]}

    def sweep() -> None:
        page.get_by_role("button", name="Run sweep").click()
        page.get_by_text("points in").wait_for(timeout=300_000)

    out["csv_download"] = _during(srv, download)
    out["viewer"] = _during(srv, view)
    out["diagnosis"] = _during(srv, diagnose)
    page.get_by_role("tab", name="Sweeps").first.click()
    out["sweep"] = _during(srv, sweep)
    page.get_by_role("tab", name="Experiment").first.click()
    return out


def bench_panel(n_browsers: int = 3, seconds: float = 60.0, n_changes: int = 10) -> dict:
    from playwright.sync_api import sync_playwright

    out: dict = {"seconds": seconds}
    with serve_process(panel=True) as srv, sync_playwright() as p:
        httpx.post(f"{srv.base}/api/mode", json={"mode": "track", "controller": "nfl"})
        time.sleep(5.0)  # past the start's own work (imports, the first blocks)
        phases = (
            ("niced", n_browsers, True, False),
            ("niced_animated", n_browsers, True, True),
            ("normal_share", n_browsers, False, False),
            ("one_browser", 1, True, False),
        )
        for name, n, nice, animate in phases:
            # the server's CPU without a browser drifts over the run (252-309 ms/s): each phase's
            # cost per browser is against a baseline of its own, just before it
            with Probe(srv.base, srv.proc.pid) as probe:
                time.sleep(min(seconds, 10.0))
            out.setdefault("no_browser", probe.figures())
            cpu0 = probe.cpu_ms_per_s
            browsers = _Browsers(p, srv.panel, n, nice, animate)
            try:
                out[name] = {
                    "animate_3d": animate,
                    "niced": nice,
                    "server_cpu_no_browser_ms_per_s": cpu0,
                    **_watch(srv, browsers, seconds, cpu0),
                }
                if name in ("niced", "normal_share"):
                    shown, ran = (np.array(x) * 1e3 for x in _page_to_page(srv.base, *browsers.pages[::2], n_changes))
                    out[name]["page_to_page_p50_ms"] = float(np.percentile(shown, 50))
                    out[name]["page_to_page_max_ms"] = float(shown.max())
                    out[name]["typed_to_rig_p50_ms"] = float(np.percentile(ran, 50))
                    out[name]["typed_to_rig_max_ms"] = float(ran.max())
                if name == "niced":
                    # the same with the watching page's group back at normal share (the others at 19):
                    # how much of the figure is the server's path and how much that page's wait for a CPU
                    _set_autogroups(browsers.dirs[2:3], 0)
                    try:
                        shown, _ = (np.array(x) * 1e3 for x in _page_to_page(srv.base, *browsers.pages[::2], n_changes))
                    finally:
                        _set_autogroups(browsers.dirs[2:3], 19)
                    out[name]["page_to_page_watcher_normal_p50_ms"] = float(np.percentile(shown, 50))
                    out[name]["page_to_page_watcher_normal_max_ms"] = float(shown.max())
                    out["work"] = _work(srv, browsers.pages[0], seconds)
                if name == "one_browser":
                    speed = speed_max(srv.base)
                    out["headless_steps_per_s"] = speed["headless_steps_per_s"]
                    out["speed_max_one_browser_steps_per_s"] = speed["speed_max_steps_per_s"]
                    out["speed_max_one_browser_ratio"] = speed["speed_max_ratio"]
            finally:
                browsers.close()
    a, m, one = out["niced"], out["niced_animated"], out["one_browser"]
    out["targets"] = TARGETS
    out["meets_targets"] = bool(
        a["lateness_p99_ms"] < TARGETS["lateness_p99_ms"]
        and a["lateness_max_without_steal_ms"] < TARGETS["lateness_max_ms"]
        and m["lateness_p99_ms"] < TARGETS["lateness_p99_animated_ms"]
        and one["lateness_p99_ms"] < TARGETS["lateness_p99_one_browser_ms"]
        and min(out[k]["page_update_hz_min"] for k in ("niced", "niced_animated", "one_browser"))
        >= TARGETS["page_update_hz"]
        and a["page_to_page_p50_ms"] < TARGETS["page_to_page_p50_ms"]
        and a["page_to_page_max_ms"] < TARGETS["page_to_page_max_ms"]
        and out["speed_max_one_browser_ratio"] >= TARGETS["speed_max_ratio"]
    )
    return out


def _lat(p: dict) -> str:
    return lateness_text(p)


def format_bench_panel(d: dict) -> str:
    lines = [
        f"panel at x1, NFL tracking, live plots shown; loop lateness over every block of each {d['seconds']:g} s phase "
        "(targets: p99 < 2 ms and max < 10 ms away from steal with 3-D paused, p99 < 5 ms animated, "
        "p99 < 1 ms with one browser; "
        ">= 20 page updates/s; page to page p50 < 100 ms, max < 300 ms)",
        f"  no browser: {_lat(d['no_browser'])}; server CPU {d['no_browser']['server_cpu_ms_per_s']:.0f} ms/s",
    ]
    names = {
        "niced": "browsers at nice 19, 3-D paused",
        "niced_animated": "browsers at nice 19, 3-D animated",
        "normal_share": "browsers at normal share, 3-D paused",
        "one_browser": "browser at nice 19, 3-D paused",
    }
    for k, what in names.items():
        p = d[k]
        line = (
            f"  {p['browsers']} {what}: {_lat(p)}; page updates {p['page_update_hz_min']:.1f}/s in the slowest; "
            f"per browser {p['server_cpu_ms_per_s_per_browser']:.0f} ms/s of server CPU and "
            f"{p['bytes_per_s_per_browser'] / 1e3:.0f} kB/s; the browsers' own CPU "
            f"{p['browsers_cpu_ms_per_s']:.0f} ms/s"
        )
        if "page_to_page_p50_ms" in p:
            line += (
                f"; a value typed in one page shows in another {p['page_to_page_p50_ms']:.0f} ms after the "
                f"typing (p50, max {p['page_to_page_max_ms']:.0f}) and runs in the rig "
                f"{p['typed_to_rig_p50_ms']:.0f} ms after it (p50, max {p['typed_to_rig_max_ms']:.0f}; "
                f"the input's {QUIET_S:g} s hold included)"
            )
        if "page_to_page_watcher_normal_p50_ms" in p:
            line += (
                f"; with the watching page's group at normal share {p['page_to_page_watcher_normal_p50_ms']:.0f} ms "
                f"(p50, max {p['page_to_page_watcher_normal_max_ms']:.0f})"
            )
        busy = p.get("page_main_thread_ms_per_s")
        if busy:
            line += (
                f"; one page's main thread busy {busy['TaskDuration']:.0f} ms/s (script {busy['ScriptDuration']:.0f}, "
                f"layout {busy['LayoutDuration']:.0f}, style {busy['RecalcStyleDuration']:.0f})"
            )
        lines.append(line)
    for k, what in (
        ("csv_download", "CSV download"),
        ("viewer", "viewer"),
        ("diagnosis", "diagnosis job"),
        ("sweep", "sweep (kv-quick, 2 workers at nice 10)"),
    ):
        w = d["work"][k]
        lines.append(f"  during a {what} from the page ({w['work_s']:.1f} s): {_lat(w)}")
    lines.append(
        f"  speed max with one browser: {d['speed_max_one_browser_ratio']:.2f} of the headless loop's rate "
        f"({d['speed_max_one_browser_steps_per_s'] / 1e6:.2f} M against {d['headless_steps_per_s'] / 1e6:.2f} M "
        f"steps/s, the medians of 3 alternations; target >= 0.5); targets met: {d['meets_targets']}"
    )
    return "\n".join(lines)
