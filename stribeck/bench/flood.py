"""``bench-server``'s flood phases: one client sends commands as fast as it may (a websocket
client at 10 000 commands/s, an HTTP client back to back) while another, calm, sets a gain
over its own websocket every 200 ms and times how soon its frames show it. The loop's
lateness, the calm client's round trip, the server's memory, and how many of the flood's
commands were applied and refused."""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import multiprocessing as mp
import threading
import time

import httpx
import numpy as np
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from stribeck.bench import procstat
from stribeck.bench.subprocess_server import serve_process

WS_FLOOD_PER_S = 10_000
CALM_EVERY_S = 0.2


def _flood_ws(url: str, seconds: float, out) -> None:
    """A child process: a websocket client sending WS_FLOOD_PER_S commands/s, in batches of one
    per 10 ms; counts the replies. On asyncio: with websockets' sync client, a send blocked on a
    full socket held up the reading of the replies, and the two ends waited on each other."""
    out.send(asyncio.run(_flood_ws_async(url, seconds)))


async def _flood_ws_async(url: str, seconds: float) -> dict:
    from websockets.asyncio.client import connect as aconnect
    from websockets.exceptions import ConnectionClosed

    counts = {"sent": 0, "ack": 0, "error": 0, "retry_after": 0}
    async with aconnect(url + "?rate=1", max_size=None) as ws:

        async def read() -> None:
            with contextlib.suppress(ConnectionClosed):
                async for text in ws:
                    m = json.loads(text)
                    if m["type"] in ("ack", "error"):
                        counts[m["type"]] += 1
                        counts["retry_after"] += "retry_after_s" in m
            counts["closed_after_s"] = round(time.perf_counter() - t0, 1)

        t0, batch = time.perf_counter(), WS_FLOOD_PER_S // 100
        reader = asyncio.create_task(read())
        with contextlib.suppress(ConnectionClosed):
            while time.perf_counter() - t0 < seconds:
                for _ in range(batch):
                    counts["sent"] += 1
                    await ws.send(_ki_command(counts["sent"]))
                await asyncio.sleep(max(0.0, t0 + counts["sent"] / WS_FLOOD_PER_S - time.perf_counter()))
        deadline = time.perf_counter() + 5.0
        while counts["ack"] + counts["error"] < counts["sent"] and not reader.done() and time.perf_counter() < deadline:
            await asyncio.sleep(0.1)
        reader.cancel()
    return counts


def _ki_command(k: int) -> str:
    body = {"op": "params", "gains": {"pi": {"ki": 1.0 + (k % 100) * 1e-3}}}
    return json.dumps({"type": "command", "id": k, "body": body})


HTTP_IN_FLIGHT = 16
"""the HTTP flood's requests at once (one at a time, each waits for the loop: about 25/s)"""


def _flood_http(base: str, seconds: float, out) -> None:
    """A child process: an HTTP client with HTTP_IN_FLIGHT PATCHes always in flight; counts the
    answers by status (``timeout``: none in 30 s)."""
    counts: dict[str, int] = {"sent": 0}
    lock = threading.Lock()
    t0 = time.perf_counter()
    with httpx.Client(base_url=base, timeout=30.0, limits=httpx.Limits(max_connections=HTTP_IN_FLIGHT)) as c:

        def worker() -> None:
            while time.perf_counter() - t0 < seconds:
                try:
                    code = str(c.patch("/api/params", json={"gains": {"pi": {"ki": 1.0}}}).status_code)
                except httpx.TimeoutException:
                    code = "timeout"
                with lock:
                    counts["sent"] += 1
                    counts[code] = counts.get(code, 0) + 1

        workers = [threading.Thread(target=worker) for _ in range(HTTP_IN_FLIGHT)]
        for w in workers:
            w.start()
        for w in workers:
            w.join()
    out.send(counts)


def _calm(url: str, stop: threading.Event, rtt: list[float]) -> None:
    """The other client: a kp over its websocket every CALM_EVERY_S; how soon a frame shows it
    [s] (an infinite time where its connection was closed)."""
    # a client of its own: the flood is another address's or, here on one machine, another token's
    with contextlib.suppress(ConnectionClosed), connect(url + "?rate=30&token=calm", max_size=None) as ws:
        k = 0
        while not stop.is_set():
            k += 1
            kp = 0.01 + 1e-4 * k
            t0 = time.perf_counter()
            ws.send(json.dumps({"type": "command", "id": k, "body": {"op": "params", "gains": {"pid": {"kp": kp}}}}))
            while time.perf_counter() - t0 < 5.0:
                m = json.loads(ws.recv(timeout=5))
                if m["type"] == "frame" and m["state"]["params"]["gains"]["pid"]["kp"] == kp:
                    rtt.append(time.perf_counter() - t0)
                    break
            stop.wait(CALM_EVERY_S)
        return
    rtt.append(math.inf)


def flood_phase(srv, kind: str, seconds: float, probe_cls) -> dict:
    """One flood (``kind`` "ws" or "http") for ``seconds``, with the calm client beside it."""
    url = srv.base.replace("http", "ws") + "/ws"
    ctx = mp.get_context("spawn")
    back, out = ctx.Pipe(duplex=False)
    target, arg = (_flood_ws, url) if kind == "ws" else (_flood_http, srv.base)
    stop, rtt = threading.Event(), []
    calm = threading.Thread(target=_calm, args=(url, stop, rtt), daemon=True)
    calm.start()
    pids = procstat.tree(srv.proc.pid)
    rss0 = procstat.rss_bytes(pids)
    child = ctx.Process(target=target, args=(arg, seconds, out), daemon=True)
    with probe_cls(srv.base, srv.proc.pid) as probe:
        child.start()
        rss_max = rss0
        while child.is_alive() and not back.poll(0.5):
            rss_max = max(rss_max, procstat.rss_bytes(pids))
        counts = back.recv()
    child.join(30)
    stop.set()
    calm.join(10)
    ms = np.array(rtt) * 1e3
    return {
        "flood": kind,
        **probe.figures(),
        "flood_counts": counts,
        "calm_round_trips": int(ms.size),
        "calm_round_trip_p50_ms": float(np.percentile(ms, 50)) if ms.size else None,
        "calm_round_trip_p99_ms": float(np.percentile(ms, 99)) if ms.size else None,
        "server_rss_mb_before": rss0 / 1e6,
        "server_rss_mb_max": rss_max / 1e6,
    }


def flood_phases(seconds: float, probe_cls) -> dict:
    """Each flood against a server of its own (a websocket flood leaves its unread commands
    in the socket until the server closes it), the NFL tracking."""
    out = {}
    for kind in ("ws", "http"):
        with serve_process() as srv:
            httpx.post(f"{srv.base}/api/mode", json={"mode": "track", "controller": "nfl"})
            time.sleep(5.0)  # past the start's own work
            out[f"flood_{kind}"] = flood_phase(srv, kind, seconds, probe_cls)
    return out


def format_flood(p: dict, lateness: str) -> str:
    c = p["flood_counts"]
    if p["flood"] == "ws":
        what = (
            f"a websocket client at {WS_FLOOD_PER_S} commands/s: {c['sent']} sent, {c['ack']} applied, "
            f"{c['error']} refused ({c['retry_after']} with retry_after)"
        )
    else:
        what = f"an HTTP client, {HTTP_IN_FLIGHT} requests in flight: {c['sent']} sent, {c.get('200', 0)} applied"
        what += f", {c.get('429', 0)} got 429"
        what += "".join(f", {v} got {k}" for k, v in c.items() if k not in ("sent", "200", "429"))
    return (
        f"  flood, {what}; {lateness}; the calm client's round trip p50 {p['calm_round_trip_p50_ms']:.1f} / "
        f"p99 {p['calm_round_trip_p99_ms']:.1f} ms over {p['calm_round_trips']}; server RSS "
        f"{p['server_rss_mb_before']:.0f} MB before, {p['server_rss_mb_max']:.0f} MB at most"
    )
