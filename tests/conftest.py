import tempfile
from pathlib import Path

import pytest
from hypothesis import settings

from core.experiments.table1 import table1


@pytest.fixture(scope="session")
def t1():
    """The whole identify -> train -> track chain, once per session (no baselines: a test of its own)."""
    return table1(baselines=False)


# the first call of a compiled function loads it from numba's cache: no per-example deadline
settings.register_profile("stribeck", deadline=None, max_examples=200)
settings.load_profile("stribeck")


@pytest.fixture(scope="module")
def browser():
    """Debian's chromium, driven by Playwright, at 1400x900."""
    playwright = pytest.importorskip("playwright.sync_api")
    from server.subprocess_server import CHROMIUM, CHROMIUM_ARGS

    if not Path(CHROMIUM).exists():
        pytest.fail("Debian's chromium is not installed (apt-get install chromium)")
    with playwright.sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(
            tempfile.mkdtemp(),
            executable_path=CHROMIUM,
            args=CHROMIUM_ARGS,
            viewport={"width": 1400, "height": 900},
            accept_downloads=True,
        )
        yield ctx
        ctx.close()


@pytest.fixture
def served(tmp_path):
    """A real server with the panel: (API base URL, panel URL, its folder)."""
    from serverutil import app_of, running_server

    from server.subprocess_server import free_port

    with running_server(tmp_path, panel_port=free_port()) as (base, server):
        panel = app_of(server).state.panel
        yield base, f"http://127.0.0.1:{panel.port}", tmp_path
