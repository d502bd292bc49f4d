"""A real uvicorn server on a free loopback port, in a thread, stopped by the test."""

from __future__ import annotations

import contextlib
import socket
import threading
import time

import httpx

from stribeck.server.app import ServeConfig
from stribeck.server.main import make_server


def port_free(port: int) -> bool:
    """Nothing listens on ``port`` and a new server could bind it (as uvicorn does, with
    SO_REUSEADDR: connections closed a moment ago may still sit in TIME_WAIT)."""
    with socket.socket() as c:
        if c.connect_ex(("127.0.0.1", port)) == 0:
            return False
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
        return True


@contextlib.contextmanager
def running_server(tmp_path, **kw):
    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    if kw.get("panel_port") is not None:
        from stribeck.web.panel import make_panel

        kw.setdefault("panel", make_panel)
        # these browsers have no GPU: the 3-D view starts paused (`serve --no-animate`) unless asked for
        kw.setdefault("animate", False)
    cfg = ServeConfig(port=port, paramsets=tmp_path / "paramsets", recordings=tmp_path / "recordings", **kw)
    server = make_server(cfg)
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    base = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 30
    try:  # a server that fails to start is stopped too, with its loop process
        while not server.started:
            assert thread.is_alive() and time.monotonic() < deadline, "server did not start"
            time.sleep(0.02)
        yield base, server
    finally:
        server.should_exit = True
        thread.join(30)
        sock.close()
        assert not thread.is_alive(), "server did not stop"
        assert port_free(port), "port still taken after stop"


def app_of(server):
    return server.config.loaded_app.app if hasattr(server.config.loaded_app, "app") else server.config.loaded_app


def wait_state(base: str, pred, timeout_s: float = 20.0, **client_kw) -> dict:
    deadline = time.monotonic() + timeout_s
    while True:
        st = httpx.get(f"{base}/api/state", **client_kw).json()
        if pred(st):
            return st
        assert time.monotonic() < deadline, f"state never matched; last: mode={st.get('mode')} trip={st.get('trip')}"
        time.sleep(0.05)
