"""What the soak puts on the server (``stribeck.bench.soak``): websocket clients that come and
go, parameter changes, a panel browser, and the recording its diagnosis jobs read."""

from __future__ import annotations

import contextlib
import os
import random
import signal
import subprocess
import tempfile
import threading
import time
from pathlib import Path

import httpx
from websockets.sync.client import connect

from stribeck.bench.subprocess_server import CHROMIUM, CHROMIUM_ARGS

CAPTURE_EVERY_S = 10.0
DIAGNOSIS_EVERY_S = 300.0
PARAMS_HZ = 50.0
CLIENTS = 10


class Clients(threading.Thread):
    """Websocket clients that connect, watch for a random while and drop, at random."""

    def __init__(self, url: str, rng: random.Random, stop: threading.Event) -> None:
        super().__init__(daemon=True)
        self.url, self.rng, self.stop, self.sessions, self.errors = url, rng, stop, 0, 0

    def run(self) -> None:
        while not self.stop.is_set():
            try:
                with connect(self.url) as ws:
                    self.sessions += 1
                    until = time.monotonic() + self.rng.uniform(0.5, 20.0)
                    while time.monotonic() < until and not self.stop.is_set():
                        ws.recv(timeout=5)
            except Exception:  # a refused or dropped connection is part of the soak
                self.errors += 1
            self.stop.wait(self.rng.uniform(0.1, 5.0))


def param_changes(base: str, stop: threading.Event) -> None:
    """A parameter change at PARAMS_HZ (the PID's kp, between two values)."""
    i = 0
    with httpx.Client(timeout=10) as http:
        while not stop.is_set():
            t0 = time.perf_counter()
            i += 1
            with contextlib.suppress(httpx.HTTPError):  # a change that times out on a loaded machine
                http.patch(f"{base}/api/params", json={"gains": {"pid": {"kp": 0.01 + 1e-4 * (i % 50)}}})
            stop.wait(max(0.0, 1.0 / PARAMS_HZ - (time.perf_counter() - t0)))


def _connections_to(port: int) -> int:
    """Established TCP connections to local ``port`` (from /proc/net/tcp and tcp6)."""
    n = 0
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with contextlib.suppress(OSError), open(table) as f:
            for line in f.readlines()[1:]:
                local, _, state = line.split()[1:4]
                n += int(local.rsplit(":", 1)[1], 16) == port and state == "01"
    return n


def panel_browser(url: str, stop: threading.Event, ready: threading.Event) -> None:
    """The panel in a headless chromium, started as a plain process: no driver. (With Playwright,
    its driver process, node, held 2.7 GB of RSS half an hour into a 60-minute soak whose page
    only watched; the soak measures the server, and that memory was the machine's.) Ready once the
    page holds a connection to the panel's port. Its scheduling group is at nice 19, as
    bench-server's browsers are: it stands in for a user's own computer (the browser is a session
    of its own, and nice orders processes only within a group; root may write the group's)."""
    port = int(url.rsplit(":", 1)[1].split("/")[0])
    before = _connections_to(port)
    profile = tempfile.mkdtemp(prefix="stribeck-soak-browser-")
    cmd = [CHROMIUM, *CHROMIUM_ARGS, f"--user-data-dir={profile}", url]
    with subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True) as proc:
        with contextlib.suppress(OSError):  # where refused, it runs at the normal share
            Path(f"/proc/{proc.pid}/autogroup").write_text("19")
        try:
            deadline = time.monotonic() + 120
            while _connections_to(port) <= before and proc.poll() is None and time.monotonic() < deadline:
                time.sleep(0.5)
            if proc.poll() is None and _connections_to(port) > before:
                ready.set()
            while not stop.wait(1.0) and proc.poll() is None:
                pass
        finally:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGTERM)
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()


def diagnosable(folder: Path) -> str:
    """A stand-in recording with an effect, in the recordings folder, for the diagnosis jobs."""
    from stribeck.core.recording.csv_io import write_csv
    from stribeck.core.recording.record import record
    from stribeck.core.standin import Standin, make_effect

    tr = record("gap-probe", Standin.unit((make_effect("cogging"),), seed=3), seed=3)
    folder.mkdir(parents=True, exist_ok=True)
    write_csv(tr, folder / "soak-cogging.csv", tr.meta)
    return "soak-cogging.csv"


def start_load(srv, rng: random.Random, stop: threading.Event, browser: bool):
    """Start the clients, the parameter changes and (with ``browser``) the panel browser against
    the server ``srv``; they run until ``stop``. Returns the threads and the event set once the
    browser's page holds a connection."""
    ws_url = srv.base.replace("http", "ws") + "/ws"
    workers = [Clients(ws_url, random.Random(rng.random()), stop) for _ in range(CLIENTS)]
    workers.append(threading.Thread(target=param_changes, args=(srv.base, stop), daemon=True))
    ready = threading.Event()
    if browser:
        workers.append(threading.Thread(target=panel_browser, args=(srv.panel, stop, ready), daemon=True))
    for w in workers:
        w.start()
    return workers, ready
