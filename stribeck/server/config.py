"""What ``stribeck serve`` starts a server with: ports, token, folders, the loop's kind, limits."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from stribeck.server.exposure import Tls
from stribeck.server.ratebound import COMMANDS_PER_S


@dataclass
class ServeConfig:
    """A server's settings, from ``stribeck serve``'s options."""

    host: str = "127.0.0.1"
    port: int = 8000
    token: str | None = None
    tls: Tls | None = None
    """the certificate and key the API, the panel and the Foxglove server serve TLS with; None = plain"""
    speed: str = "1"
    recordings: Path = Path("recordings")
    paramsets: Path = Path("paramsets")
    panel_port: int | None = None
    """the viser panel's port; None = no panel"""
    panel: Callable[..., Any] | None = None
    """builds the panel: ``panel(lt, hub, cfg, diagnoses)`` -> an object with ``stop()``; handed in
    by the entry point (``stribeck.cli``), so the server never imports the page"""
    foxglove_port: int | None = None
    """the Foxglove WebSocket server's port (0: any free one); None = none"""
    loop: str = "process"
    """where the loop runs: "process" (a child process: its own interpreter lock) or "thread"
    (in this process: tests that reach into the loop)"""
    commands_per_s: float = COMMANDS_PER_S
    """each client's command rate bound [1/s] (a client: an address and the token it offers)"""
    max_clients: int = 64
    """websocket clients at once; one more is closed with code 1013 (try again later)"""
    max_browsers: int = 8
    """panel browsers at once; one more is refused with a notice (see stribeck/web/browsers.py)"""
    animate: bool = True
    """the 3-D view starts moving with the rig (the Experiment tab's "Animate 3-D view"); off for a
    machine without a GPU, whose browser re-renders each move in software"""
    allowed_origins: tuple[str, ...] = ()
    """extra origins (scheme://host:port) allowed on the websocket, beyond loopback and host"""
