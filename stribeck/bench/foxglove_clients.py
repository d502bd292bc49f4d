"""Foxglove clients for ``bench-server``: each subscribes to every channel the server advertises
and counts what it receives. Just enough of the client side of the protocol to subscribe (the
server is foxglove-sdk's; the independent client of the tests is npm's @foxglove/ws-protocol)."""

from __future__ import annotations

import json
import threading

from websockets.sync.client import connect

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


class FoxgloveWatcher(threading.Thread):
    """One client: subscribed to all channels; ``messages`` and ``bytes`` received."""

    def __init__(self, url: str) -> None:
        super().__init__(daemon=True)
        self.url, self.messages, self.bytes = url, 0, 0
        self.stop, self.ready = threading.Event(), threading.Event()

    def run(self) -> None:
        with connect(self.url, subprotocols=SUBPROTOCOLS, max_size=None) as ws:
            while not self.stop.is_set():
                try:
                    data = ws.recv(timeout=1.0)
                except TimeoutError:
                    continue
                self.bytes += len(data)
                if isinstance(data, bytes):
                    self.messages += 1
                    continue
                m = json.loads(data)
                if m.get("op") == "advertise":
                    subs = [{"id": c["id"], "channelId": c["id"]} for c in m["channels"]]
                    ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                    self.ready.set()


def watch(url: str, n: int, ready, start, stop, out) -> None:
    """A child process: ``n`` Foxglove clients; sends back the messages and bytes each received
    between ``start`` and ``stop``."""
    clients = [FoxgloveWatcher(url) for _ in range(n)]
    for c in clients:
        c.start()
        c.ready.wait(10)
    ready.set()
    start.wait()
    c0 = [(c.messages, c.bytes) for c in clients]
    stop.wait()
    out.send([(c.messages - m, c.bytes - b) for c, (m, b) in zip(clients, c0, strict=True)])
    for c in clients:
        c.stop.set()
    for c in clients:
        c.join(5)
