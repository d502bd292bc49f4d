"""``stribeck serve`` in a process of its own on free loopback ports, for the benchmarks
(browsers and clients are other processes too) and the crash tests."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
"""Debian's chromium as this project's machines need it started (no sandbox as root, no network)"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Served:
    proc: subprocess.Popen
    base: str
    """the API's base URL"""
    panel: str | None
    """the panel's URL, if it runs"""
    folder: Path
    """holds recordings/ and paramsets/"""
    foxglove: str | None = None
    """the Foxglove server's ws:// URL, if it runs"""


@contextlib.contextmanager
def serve_process(
    panel: bool = False,
    folder: Path | None = None,
    loop: str = "process",
    env: dict | None = None,
    foxglove: bool = False,
) -> Iterator[Served]:
    """Start the server (``env``: variables added to its environment), wait until it announces
    its ports, stop it with SIGTERM afterwards. Its log (stderr) goes to ``folder/server.log``."""
    folder = Path(folder or tempfile.mkdtemp())
    folder.mkdir(parents=True, exist_ok=True)
    port = free_port()
    cmd = [
        sys.executable,
        "-m",
        "stribeck.cli",
        "serve",
        "--port",
        str(port),
        "--recordings",
        str(folder / "recordings"),
        "--paramsets",
        str(folder / "paramsets"),
    ]
    cmd += ["--panel-port", str(free_port())] if panel else ["--no-panel"]
    cmd += ["--foxglove-port", str(free_port())] if foxglove else ["--no-foxglove"]
    cmd += ["--loop", loop]
    log = open(folder / "server.log", "w")  # noqa: SIM115 (closed below, after the process)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=log, text=True, env={**os.environ, **(env or {})})
    try:
        api = panel_url = fox_url = None
        while api is None or (panel and panel_url is None) or (foxglove and fox_url is None):  # viser prints a banner
            line = proc.stdout.readline()
            if not line:
                raise RuntimeError("the server exited before it announced its ports")
            if line.startswith("stribeck: API on "):
                api = f"http://127.0.0.1:{port}"
            elif line.startswith("stribeck: panel on "):
                panel_url = line.strip().rsplit(" ", 1)[-1]
            elif line.startswith("stribeck: Foxglove on "):
                fox_url = line.strip().rsplit(" ", 1)[-1]
        yield Served(proc, api, panel_url, folder, fox_url)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(10)
        proc.stdout.close()
        log.close()
