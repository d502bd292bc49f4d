import os

from stribeck.core.proc import MATH_THREAD_VARS, MATH_THREADS  # imports no math library

# One BLAS and OpenMP thread per test process and per process it starts (they inherit the
# environment): idle OpenBLAS and libgomp threads spin for the CPU, and under two xdist workers
# they took a third of the CPU from the servers' loops and diagnoses (docs/contributing.md).
for _var in MATH_THREAD_VARS:
    os.environ.setdefault(_var, str(MATH_THREADS))

from stribeck.core.numba_cache import use_numba_cache_dir

use_numba_cache_dir()  # before any compiled module is imported

import inspect
from functools import cache
from pathlib import Path

import pytest
from hypothesis import settings

from stribeck.core.experiments.table1 import table1

SERVES = ("running_server", "served", '"serve"')
"""what a test module names when it starts a real server (a uvicorn in-process or `stribeck serve`)"""


@cache
def _serves(module) -> bool:
    return any(s in inspect.getsource(module) for s in SERVES)


def pytest_collection_modifyitems(items):
    """Each test marked by what it runs: ``browser`` (a real chromium), ``server`` (a real
    server), else ``unit``; ``slow`` is marked by hand."""
    for item in items:
        if "browser" in item.fixturenames:
            item.add_marker(pytest.mark.browser)
            # under pytest-xdist (--dist loadgroup) one worker takes every browser test in turn:
            # two chromiums at once on two cores starve the servers they watch
            item.add_marker(pytest.mark.xdist_group("browser"))
        if "served" in item.fixturenames or _serves(item.module):
            item.add_marker(pytest.mark.server)
        elif "browser" not in item.fixturenames:
            item.add_marker(pytest.mark.unit)


@pytest.fixture(scope="session")
def t1():
    """The whole identify -> train -> track chain, once per session (no baselines: a test of its own)."""
    return table1(baselines=False)


# the first call of a compiled function loads it from numba's cache: no per-example deadline
settings.register_profile("stribeck", deadline=None, max_examples=200)
settings.load_profile("stribeck")


class Chromium:
    """Debian's chromium; each page opens in a browser context of its own, closed with it, so
    that no idle keep-alive socket of a closed page holds the server's stop."""

    def __init__(self, browser) -> None:
        self._browser = browser

    def new_page(self):
        return self._browser.new_page(viewport={"width": 1400, "height": 900}, accept_downloads=True)


@pytest.fixture(scope="module")
def browser():
    """Debian's chromium, driven by Playwright, its pages at 1400x900."""
    playwright = pytest.importorskip("playwright.sync_api")
    from stribeck.bench.subprocess_server import CHROMIUM, CHROMIUM_ARGS

    if not Path(CHROMIUM).exists():
        pytest.fail("Debian's chromium is not installed (apt-get install chromium)")
    with playwright.sync_playwright() as p:
        # launch() gives the browser a fresh --user-data-dir of Playwright's own
        br = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield Chromium(br)
        br.close()


@pytest.fixture
def served(tmp_path, request):
    """A real server with the panel: (API base URL, panel URL, its folder); its 3-D view paused
    unless the test is marked ``animated``."""
    from serverutil import app_of, running_server

    from stribeck.bench.subprocess_server import free_port

    animate = request.node.get_closest_marker("animated") is not None
    with running_server(tmp_path, panel_port=free_port(), animate=animate) as (base, server):
        panel = app_of(server).state.panel
        yield base, f"http://127.0.0.1:{panel.port}", tmp_path
