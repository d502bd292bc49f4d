"""``stribeck bench-server``: the server at real-time pacing with 0 (the baseline), 1 and 10
websocket clients: block lateness p50/p99/max, command round trip (PATCH -> value seen in a
frame) p50/p99, frames per second per client, loop CPU; and the shutdown time."""

from __future__ import annotations

import json
import signal
import threading
import time

import httpx
import numpy as np
from websockets.sync.client import connect

from server.subprocess_server import serve_process

TARGETS = {"lateness_p99_ms": 2.0, "round_trip_p99_ms": 20.0, "shutdown_s": 2.0}


class _Client(threading.Thread):
    def __init__(self, url: str) -> None:
        super().__init__(daemon=True)
        self.url, self.frames, self.stop = url, 0, threading.Event()
        self.watch: tuple[float, float] | None = None  # (kp to see, time sent)
        self.rtt: list[float] = []
        self.ready = threading.Event()

    def run(self) -> None:
        with connect(self.url) as ws:
            self.ready.set()
            while not self.stop.is_set():
                m = json.loads(ws.recv(timeout=5))
                if m["type"] != "frame":
                    continue
                self.frames += 1
                w = self.watch
                if w is not None and m["state"]["params"]["gains"]["pid"]["kp"] == w[0]:
                    self.rtt.append(time.perf_counter() - w[1])
                    self.watch = None


def _phase(base: str, n_clients: int, seconds: float, n_commands: int) -> dict:
    """One phase; the server's lateness window holds its last 2000 blocks (10 s at x1), so a
    phase of 10 s is read off exactly by the state at its end."""
    clients = [_Client(base.replace("http", "ws") + "/ws") for _ in range(n_clients)]
    for c in clients:
        c.start()
        c.ready.wait(10)
    with httpx.Client() as http:
        s0, t0 = http.get(f"{base}/api/state").json(), time.perf_counter()
        for i in range(n_commands):
            kp = 0.01 + 1e-4 * (i + 1)
            if clients:
                clients[0].watch = (kp, time.perf_counter())
            http.patch(f"{base}/api/params", json={"gains": {"pid": {"kp": kp}}})
            time.sleep(seconds / max(1, n_commands))
        if not n_commands:
            time.sleep(seconds)
        s1, wall = http.get(f"{base}/api/state").json(), time.perf_counter() - t0
    for c in clients:
        c.stop.set()
    for c in clients:
        c.join(10)
    rtt = np.array(clients[0].rtt) * 1e3 if clients else None
    return {
        "clients": n_clients,
        "blocks": s1["blocks"] - s0["blocks"],
        "lateness_window_blocks": s1["lateness_window_blocks"],
        "lateness_p50_ms": s1["lateness_p50_ms"],
        "lateness_p99_ms": s1["lateness_p99_ms"],
        "lateness_max_ms": s1["lateness_max_ms"],
        "round_trip_p50_ms": float(np.percentile(rtt, 50)) if clients else None,
        "round_trip_p99_ms": float(np.percentile(rtt, 99)) if clients else None,
        "round_trips": int(rtt.size) if clients else 0,
        "frames_per_s_per_client": float(np.mean([c.frames for c in clients]) / wall) if clients else None,
        "loop_cpu_fraction": (s1["loop_cpu_s"] - s0["loop_cpu_s"]) / wall,
        "realtime_factor": s1["realtime_factor"],
    }


def bench_server(seconds: float = 10.0, n_commands: int = 100) -> dict:
    """Runs ``stribeck serve`` as its own process (browsers are other processes too) and
    drives it from this one."""
    with serve_process() as srv:
        time.sleep(1.0)
        phases = {f"clients_{n}": _phase(srv.base, n, seconds, n_commands if n else 0) for n in (0, 1, 10)}
        t0 = time.perf_counter()
        srv.proc.send_signal(signal.SIGTERM)
        srv.proc.wait(30)
        shutdown = time.perf_counter() - t0
    base0 = phases["clients_0"]["lateness_p99_ms"]
    return {
        **phases,
        "shutdown_s": shutdown,
        "lateness_p99_ratio_10_clients_vs_none": phases["clients_10"]["lateness_p99_ms"] / base0 if base0 else None,
        "targets": TARGETS,
        "meets_targets": bool(
            phases["clients_10"]["lateness_p99_ms"] < TARGETS["lateness_p99_ms"]
            and phases["clients_10"]["round_trip_p99_ms"] < TARGETS["round_trip_p99_ms"]
            and shutdown < TARGETS["shutdown_s"]
        ),
    }


def format_bench_server(d: dict) -> str:
    lines = [
        "stribeck serve at x1, 5 ms blocks, clients in another process "
        "(targets: lateness p99 < 2 ms, round trip p99 < 20 ms with 10 clients; shutdown < 2 s)"
    ]
    for n in (0, 1, 10):
        p = d[f"clients_{n}"]
        rt = (
            (
                f"round trip p50 {p['round_trip_p50_ms']:.1f} / p99 {p['round_trip_p99_ms']:.1f} ms, "
                f"{p['frames_per_s_per_client']:.1f} frames/s/client"
            )
            if n
            else "baseline, no client"
        )
        lines.append(
            f"  {n:2d} clients: lateness p50 {p['lateness_p50_ms']:.3f} / p99 {p['lateness_p99_ms']:.3f} / "
            f"max {p['lateness_max_ms']:.2f} ms, loop CPU {100 * p['loop_cpu_fraction']:.1f} %; {rt}"
        )
    lines.append(
        f"  lateness p99, 10 clients vs none: {d['lateness_p99_ratio_10_clients_vs_none']:.2f}x; "
        f"shutdown {d['shutdown_s']:.2f} s; targets met: {d['meets_targets']}"
    )
    return "\n".join(lines)
