"""``stribeck serve``: the loop, the API and the page (handed in by the entry point), in one process.
Ctrl-C or SIGTERM stops uvicorn, whose lifespan stops the loop (its thread or process); the ports are freed."""

from __future__ import annotations

import contextlib
import faulthandler
import os
import signal
import socket
import sys
from pathlib import Path

import uvicorn
from uvicorn.protocols.websockets.websockets_sansio_impl import WebSocketsSansIOProtocol

from stribeck.core.proc import one_math_thread
from stribeck.server import realtime
from stribeck.server.app import ServeConfig, create_app
from stribeck.server.exposure import Door, Tls, door_for, is_loopback

WS_MAX_BYTES = 2 * 1024 * 1024
"""the protocol's limit; messages over the app's own 64 KiB get an error reply below it"""


WS_SEND_BUFFER_BYTES = 64 * 1024


class BoundedWebSocketProtocol(WebSocketsSansIOProtocol):
    """uvicorn's websocket protocol with a fixed, small send buffer per connection (the kernel's
    own grows to megabytes): a client that stops reading fills it within a second, sends then
    wait, and the app's bounded frame queue drops that client's oldest frames instead."""

    def connection_made(self, transport) -> None:
        sock = transport.get_extra_info("socket")
        if sock is not None:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, WS_SEND_BUFFER_BYTES)
        transport.set_write_buffer_limits(high=WS_SEND_BUFFER_BYTES)
        super().connection_made(transport)


class Server(uvicorn.Server):
    """uvicorn's server that says where it listens once it does, and exits 0 after a stop by
    SIGTERM or SIGINT (uvicorn raises the signal again once it has shut down, which made the
    exit status 143 or 130 for what is this server's normal way out)."""

    announce: str | None = None
    notices: tuple[str, ...] = ()
    """lines printed after the ports (the made token, an open door)"""

    @contextlib.contextmanager
    def capture_signals(self):
        with super().capture_signals():
            yield
            self._captured_signals.clear()

    async def startup(self, sockets=None) -> None:
        await super().startup(sockets)
        if self.announce and self.started:
            print(self.announce, flush=True)
            state = getattr(self.config.loaded_app, "app", self.config.loaded_app).state
            s, host = "s" if self.config.is_ssl else "", self.config.host
            if state.panel is not None:
                print(f"stribeck: panel on http{s}://{host}:{state.panel.port}", flush=True)
            if state.foxglove is not None:
                print(f"stribeck: Foxglove on ws{s}://{host}:{state.foxglove.port}", flush=True)
            for line in self.notices:
                print(line, flush=True)


def announcements(cfg: ServeConfig, door: Door) -> tuple[str, tuple[str, ...]]:
    """The API's line, and the lines after the ports: the made token with the URLs that carry
    it (as Jupyter prints), or the warning of a network host without one."""
    base = f"http{'s' if cfg.tls else ''}://{cfg.host}:{cfg.port}"
    api = f"stribeck: API on {base}/api (docs: /docs, websocket: /ws)"
    api += "; commands need the token" if cfg.token else ""
    if door.made:
        return api, (
            f"stribeck: {cfg.host} is not loopback and no token was given, so the server made one: {door.token}",
            f"stribeck:     API: Authorization: Bearer {door.token}, or as in {base}/api/stop?token={door.token}",
            f"stribeck:     websocket: {base.replace('http', 'ws', 1)}/ws?token={door.token}",
            "stribeck:     panel: Experiment > Access; Foxglove: the parameter /session/token",
        )
    if not cfg.token and not is_loopback(cfg.host):
        warning = f"stribeck: WARNING: {cfg.host} is not loopback and no token: anyone who reaches it drives the rig"
        return api, (warning,)
    return api, ()


def make_server(cfg: ServeConfig, log_level: str = "warning") -> Server:
    config = uvicorn.Config(
        create_app(cfg),
        host=cfg.host,
        port=cfg.port,
        log_level=log_level,
        ws_max_size=WS_MAX_BYTES,
        ws=BoundedWebSocketProtocol,
        # no permessage-deflate: each connection's zlib state (about 150 kB) came and went in the
        # C heap with the soak's clients, and the heap kept growing (+9 MB in 5 minutes; flat
        # without it); a lab network carries the frames as they are
        ws_per_message_deflate=False,
        lifespan="on",
        timeout_graceful_shutdown=2,
        ssl_certfile=cfg.tls.certfile if cfg.tls else None,
        ssl_keyfile=cfg.tls.keyfile if cfg.tls else None,
    )
    return Server(config)


def serve(args, panel=None) -> int:
    """``stribeck serve``; ``panel`` builds the page (see ``ServeConfig.panel``)."""
    # a short switch interval lets the loop thread take the interpreter back promptly
    # from the API's threads, keeping block lateness well under a millisecond
    sys.setswitchinterval(0.0005)
    realtime.limit_arenas()  # before the server's threads start, which would each take an arena
    realtime.fix_mmap_threshold()
    one_math_thread()  # before the loop and the diagnoses start: they inherit it
    if hasattr(signal, "SIGUSR1"):  # `kill -USR1 PID` writes every thread's stack to stderr
        faulthandler.register(signal.SIGUSR1, all_threads=True)
    if hasattr(signal, "SIGUSR2"):  # `kill -USR2 PID` starts tracemalloc, then says what it kept
        signal.signal(signal.SIGUSR2, realtime.report_memory_growth)
    door = door_for(args.host, args.token or os.environ.get("STRIBECK_TOKEN"), args.allow_no_token)
    cfg = ServeConfig(
        host=args.host,
        port=args.port,
        token=door.token,
        tls=Tls.from_args(args.ssl_certfile, args.ssl_keyfile),
        speed=args.speed,
        recordings=Path(args.recordings),
        paramsets=Path(args.paramsets),
        panel_port=None if args.no_panel else args.panel_port,
        foxglove_port=None if args.no_foxglove else args.foxglove_port,
        panel=panel,
        max_clients=args.max_clients,
        commands_per_s=args.max_commands_per_s,
        max_browsers=args.max_browsers,
        animate=not args.no_animate,
        loop=args.loop,
    )
    server = make_server(cfg)
    server.announce, server.notices = announcements(cfg, door)
    server.run()
    return 0 if server.started else 1
