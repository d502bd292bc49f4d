"""Screenshots of every tab of the panel at three window sizes, for docs/screenshots/:
``python tests/screenshots.py [--out DIR] [--trip]``. A real server in this process, the
rig tracking (so the plots and the 3-D view move), Debian's chromium through Playwright.
``--trip`` also shrinks the overspeed limit so the rig trips, to show the trip banner."""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE), str(HERE.parent)]

TABS = ("Experiment", "Gains", "Network", "Trace", "Sets", "Diagnose", "Sweeps")
SIZES = ((1280, 720), (1400, 900), (1920, 1080))
OUT = HERE.parent / "docs" / "screenshots"


def shoot(browser, url: str, out: Path, size: tuple[int, int], tag: str = "", tabs=TABS) -> list[Path]:
    """One PNG per tab of a new page at ``size``; returns the files. A new page, not a
    resized one: after a resize viser's plots draw no axes until their data's range moves."""
    from pagekit import open_page

    page = open_page(browser, url)
    page.set_viewport_size({"width": size[0], "height": size[1]})
    time.sleep(3.0)  # the dock layout settles, the plots get data
    files = []
    for tab in tabs:
        page.get_by_role("tab", name=tab).click()
        time.sleep(1.0)
        f = out / f"{tab.lower()}-{size[0]}x{size[1]}{tag}.png"
        page.screenshot(path=str(f))
        files.append(f)
    page.close()
    return files


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--trip", action="store_true", help="trip the rig first: the banner in every shot")
    ap.add_argument("--tabs", nargs="+", choices=TABS, default=TABS, help="only these tabs")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)

    import httpx
    from playwright.sync_api import sync_playwright
    from serverutil import app_of, running_server, wait_state

    from stribeck.bench.subprocess_server import CHROMIUM, CHROMIUM_ARGS, free_port

    tmp = Path(tempfile.mkdtemp())
    with running_server(tmp, panel_port=free_port(), animate=True) as (base, server), sync_playwright() as p:
        url = f"http://127.0.0.1:{app_of(server).state.panel.port}"
        browser = p.chromium.launch_persistent_context(
            tempfile.mkdtemp(), executable_path=CHROMIUM, args=CHROMIUM_ARGS, viewport={"width": 1400, "height": 900}
        )
        if args.trip:
            httpx.patch(f"{base}/api/params", json={"limits": {"overspeed_rps": 2.0}}).raise_for_status()
        httpx.post(f"{base}/api/mode", json={"mode": "track", "controller": "nfl"}).raise_for_status()
        if args.trip:
            wait_state(base, lambda s: s["trip"] is not None)
        time.sleep(6.0)  # the plots fill their window
        for size in SIZES:
            for f in shoot(browser, url, args.out, size, "-trip" if args.trip else "", args.tabs):
                print(f)
        browser.close()


if __name__ == "__main__":
    main()
