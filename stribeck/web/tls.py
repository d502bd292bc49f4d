"""The panel over TLS. viser 1.1 takes no TLS settings, but its server is websockets' ``serve``,
which does (``ssl=``): for the span of a ViserServer's start, that ``serve`` is given ours. Its
page already turns ``https://`` into ``wss://`` for its own connection."""

from __future__ import annotations

import contextlib
import functools
import ssl
import threading
from collections.abc import Iterator

import websockets.asyncio.server as ws_server

_lock = threading.Lock()  # one patched start at a time


@contextlib.contextmanager
def viser_tls(context: ssl.SSLContext | None) -> Iterator[None]:
    """A ViserServer made inside serves TLS with ``context`` (plain where it is None)."""
    if context is None:
        yield
        return
    with _lock:
        plain = ws_server.serve
        ws_server.serve = functools.partial(plain, ssl=context)
        try:
            yield
        finally:
            ws_server.serve = plain
