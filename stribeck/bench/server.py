"""``stribeck bench-server``: the server (its own process) while the NFL tracks at x1, with 0
(the baseline), 1 and 10 websocket clients and 500 attempted connections: loop lateness over
every block of each phase (p50/p99/max), command round trip (PATCH -> value seen in a frame),
frames and bytes per second per client, the server's CPU per client; speed ``max`` against the
headless loop's rate measured in the same run; and the shutdown time."""

from __future__ import annotations

import asyncio
import json
import multiprocessing as mp
import signal
import threading
import time

import httpx
import numpy as np
from websockets.sync.client import connect

from stribeck.bench import flood, foxglove_clients, procstat
from stribeck.bench.subprocess_server import serve_process
from stribeck.server.realtime import StealClock

WS_CLIENTS = (0, 1, 5, 10)
"""websocket clients of each phase (0: the baseline)"""
FOXGLOVE_CLIENTS = (1, 5)
"""Foxglove clients of each phase, against as many websocket clients"""

TARGETS = {
    "lateness_p99_ms": 2.0,
    "lateness_max_ms": 10.0,
    "round_trip_p99_ms": 20.0,
    "shutdown_s": 2.0,
    "speed_max_ratio": 0.5,
}


class _Client(threading.Thread):
    def __init__(self, url: str) -> None:
        super().__init__(daemon=True)
        self.url, self.frames, self.bytes, self.stop = url, 0, 0, threading.Event()
        self.watch: tuple[float, float, float] | None = None  # (kp to see, time sent, steal then [s])
        self.rtt: list[float] = []
        self.rtt_stolen: list[bool] = []  # whether the hypervisor took CPU time during that round trip
        self.steal = StealClock()
        self.ready = threading.Event()

    def run(self) -> None:
        with connect(self.url) as ws:
            self.ready.set()
            while not self.stop.is_set():
                text = ws.recv(timeout=5)
                self.bytes += len(text)
                m = json.loads(text)
                if m["type"] != "frame":
                    continue
                self.frames += 1
                w = self.watch
                if w is not None and m["state"]["params"]["gains"]["pid"]["kp"] == w[0]:
                    self.rtt.append(time.perf_counter() - w[1])
                    self.rtt_stolen.append(self.steal.read_s() > w[2])
                    self.watch = None
        self.steal.close()


class Probe:
    """The server's figures over a stretch of wall time: loop lateness over every block (from
    ``/api/loop/lateness``) and the CPU of the server's process tree [ms per s]."""

    def __init__(self, base: str, pid: int) -> None:
        self.base, self.pid = base, pid

    def __enter__(self) -> Probe:
        self._pids = procstat.tree(self.pid)
        st = httpx.get(f"{self.base}/api/state").json()
        self._b0, self._sim0 = st["blocks"], st["sim_time_s"]
        self._c0, self._t0 = procstat.cpu_s(self._pids), time.perf_counter()
        return self

    def __exit__(self, *exc) -> None:
        self.wall_s = time.perf_counter() - self._t0
        self.cpu_ms_per_s = 1e3 * (procstat.cpu_s(self._pids) - self._c0) / self.wall_s
        st = httpx.get(f"{self.base}/api/state").json()
        self.state = st
        answer = httpx.get(f"{self.base}/api/loop/lateness", params={"blocks": st["blocks"] - self._b0})
        self.lateness = answer.raise_for_status().json()  # 422 where the loop published no block
        # the state keeps the last 20 events: the phase's late blocks, where they were not crowded out
        self.late_blocks = [e for e in st["events"] if e["kind"] == "late_block" and e["t_s"] >= self._sim0]

    def figures(self) -> dict:
        return {
            "seconds": self.wall_s,
            "lateness_blocks": self.lateness["blocks"],
            "lateness_p50_ms": self.lateness.get("p50_ms"),
            "lateness_p99_ms": self.lateness.get("p99_ms"),
            "lateness_max_ms": self.lateness.get("max_ms"),
            "lateness_max_without_steal_ms": self.lateness.get("max_ms_without_steal"),
            "host_steal_ms_per_s": self.lateness.get("steal_ms", 0.0) / self.wall_s,
            "server_cpu_ms_per_s": self.cpu_ms_per_s,
            "realtime_factor": self.state["realtime_factor"],
            "late_blocks": self.late_blocks,
        }


def _start(clients: list[_Client]) -> None:
    for c in clients:
        c.start()
        c.ready.wait(10)


def _stop(clients: list[_Client]) -> None:
    for c in clients:
        c.stop.set()
    for c in clients:
        c.join(10)


def _watchers(url: str, n: int, ready, start, stop, out) -> None:
    """A child process: ``n`` websocket clients that only watch; sends back the frames and
    bytes each received between ``start`` and ``stop``."""
    clients = [_Client(url) for _ in range(n)]
    _start(clients)
    ready.set()
    start.wait()
    c0 = [(c.frames, c.bytes) for c in clients]
    stop.wait()
    out.send([(c.frames - f, c.bytes - b) for c, (f, b) in zip(clients, c0, strict=True)])
    _stop(clients)


def _fox_phase(srv, n: int, seconds: float) -> dict:
    """``n`` Foxglove clients, each subscribed to every channel, in a child process, while the
    NFL tracks: the loop's lateness and the server's CPU, and what each client received."""
    ctx = mp.get_context("spawn")
    ready, start, stop = ctx.Event(), ctx.Event(), ctx.Event()
    back, out = ctx.Pipe(duplex=False)
    child = ctx.Process(target=foxglove_clients.watch, args=(srv.foxglove, n, ready, start, stop, out), daemon=True)
    child.start()
    ready.wait(60)
    with Probe(srv.base, srv.proc.pid) as probe:
        start.set()
        time.sleep(seconds)
        stop.set()
        counts = back.recv()
    child.join(20)
    return {
        "foxglove_clients": n,
        **probe.figures(),
        "messages_per_s_per_client": float(np.mean([m for m, _ in counts]) / probe.wall_s),
        "bytes_per_s_per_client": float(np.mean([b for _, b in counts]) / probe.wall_s),
    }


def _phase(srv, n_clients: int, seconds: float, n_commands: int) -> dict:
    """``n_clients`` watch at 30 Hz: the one whose round trip is timed (with the commands) in
    this process, the others in a child process of their own. They stand in for other users'
    computers: as threads of this process, each parsing every 26 kB frame under its interpreter
    lock, they delayed the timed client's own reading (the figures: docs/performance.md, "Round
    trip with 10 clients"). The commands come at random phases of the loop's 5 ms blocks (at a
    fixed spacing they met the blocks at one phase)."""
    base = srv.base
    url = base.replace("http", "ws") + "/ws"
    clients = [_Client(url)] if n_clients else []
    _start(clients)  # first: the server wakes its clients in the order they came
    ctx = mp.get_context("spawn")
    others = None
    if n_clients > 1:
        ready, start, stop = ctx.Event(), ctx.Event(), ctx.Event()
        back, out = ctx.Pipe(duplex=False)
        others = ctx.Process(target=_watchers, args=(url, n_clients - 1, ready, start, stop, out), daemon=True)
        others.start()
        ready.wait(60)
    rng = np.random.default_rng(0)
    with httpx.Client() as http, Probe(base, srv.proc.pid) as probe:
        c0 = [(c.frames, c.bytes) for c in clients]
        if others is not None:
            start.set()
        for i in range(n_commands):
            kp = 0.01 + 1e-4 * (i + 1)
            if clients:
                clients[0].watch = (kp, time.perf_counter(), clients[0].steal.read_s())
            http.patch(f"{base}/api/params", json={"gains": {"pid": {"kp": kp}}})
            time.sleep(seconds / max(1, n_commands) * rng.uniform(0.9, 1.1))
        if not n_commands:
            time.sleep(seconds)
        counts = [(c.frames - f, c.bytes - b) for c, (f, b) in zip(clients, c0, strict=True)]
        if others is not None:
            stop.set()
            counts += back.recv()
    _stop(clients)
    if others is not None:
        others.join(20)
    rtt = np.array(clients[0].rtt) * 1e3 if clients else None
    clear = rtt[~np.array(clients[0].rtt_stolen, bool)] if clients else None
    return {
        "clients": n_clients,
        **probe.figures(),
        "round_trip_p50_ms": float(np.percentile(rtt, 50)) if clients else None,
        "round_trip_p99_ms": float(np.percentile(rtt, 99)) if clients else None,
        "round_trip_p99_without_steal_ms": float(np.percentile(clear, 99)) if clients and clear.size else None,
        "round_trips": int(rtt.size) if clients else 0,
        "round_trips_with_steal": int(rtt.size - clear.size) if clients else 0,
        "frames_per_s_per_client": float(np.mean([f for f, _ in counts]) / probe.wall_s) if clients else None,
        "bytes_per_s_per_client": float(np.mean([b for _, b in counts]) / probe.wall_s) if clients else None,
    }


async def _connections(url: str, n: int, hold_s: float) -> dict:
    """Open ``n`` websockets at once and hold them: how many watch, how many got 1013."""
    from websockets.asyncio.client import connect as aconnect
    from websockets.exceptions import ConnectionClosed

    codes: list[int | None] = []

    async def one() -> None:
        try:
            async with aconnect(url, open_timeout=30) as ws:
                deadline = time.perf_counter() + hold_s
                while time.perf_counter() < deadline:
                    await asyncio.wait_for(ws.recv(), 5)
                codes.append(None)
        except ConnectionClosed as exc:
            codes.append(exc.rcvd.code if exc.rcvd else None)
        except (OSError, TimeoutError):
            codes.append(-1)

    await asyncio.gather(*(one() for _ in range(n)))
    return {
        "attempted": n,
        "watched": codes.count(None),
        "refused_1013": codes.count(1013),
        "failed": len(codes) - codes.count(None) - codes.count(1013),
    }


def headless_steps_per_s(seconds: float = 3.0) -> float:
    """The loop's own rate in this process, in the server's max-speed blocks [steps/s]."""
    from stribeck.core.loop import ClosedLoop, LoopConfig
    from stribeck.core.params import GAIN_SETS, NOMINAL_RIG
    from stribeck.server.loop.pacer import BLOCK_MAX_SPEED_S

    block_steps = round(BLOCK_MAX_SPEED_S / NOMINAL_RIG.dt_s)
    loop = ClosedLoop(LoopConfig(controller="nfl", gains=GAIN_SETS["sim"]["nfl"]))
    loop.run(10)  # compile / load the cache outside the timing
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        loop.run(block_steps)
        n += block_steps
    return n / (time.perf_counter() - t0)


def speed_max(base: str, pairs: int = 3, seconds: float = 3.0) -> dict:
    """The server's loop at speed ``max`` against the headless loop in this process, in
    ``pairs`` alternations of the two (``seconds`` each; the host's share of the CPUs changes
    from minute to minute): the median of each [steps/s] and of the pairs' ratios. Back to x1
    after each, Track restarted at the end. Raises if the loop left Track meanwhile (a trip:
    a rig at rest steps faster than one that tracks)."""
    from stribeck.core.params import NOMINAL_RIG

    rows = []
    for _ in range(pairs):
        headless = headless_steps_per_s(seconds)
        httpx.patch(f"{base}/api/params", json={"speed": "max"})
        time.sleep(1.0)
        st0, t0 = httpx.get(f"{base}/api/state").json(), time.perf_counter()
        time.sleep(seconds)
        st1, t1 = httpx.get(f"{base}/api/state").json(), time.perf_counter()
        httpx.patch(f"{base}/api/params", json={"speed": "1"})
        if st1["mode"] != "track" or st1["trip"] is not None:
            raise RuntimeError(f"the loop left Track at speed max ({st1['mode']}, trip {st1['trip']})")
        rows.append((headless, (st1["sim_time_s"] - st0["sim_time_s"]) / (t1 - t0) / NOMINAL_RIG.dt_s))
    httpx.post(f"{base}/api/mode", json={"mode": "track", "controller": "nfl"})
    h, m = np.array(rows).T
    return {
        "headless_steps_per_s": float(np.median(h)),
        "speed_max_steps_per_s": float(np.median(m)),
        "speed_max_ratio": float(np.median(m / h)),
        "speed_max_pairs_steps_per_s": rows,
    }


def bench_server(seconds: float = 60.0, n_commands: int = 100, connections: int = 500) -> dict:
    """Runs ``stribeck serve`` as its own process (browsers are other processes too) and
    drives it from this one."""
    with serve_process(foxglove=True) as srv:
        httpx.post(f"{srv.base}/api/mode", json={"mode": "track", "controller": "nfl"})
        time.sleep(5.0)  # past the start's own work (imports, the first blocks)
        phases = {f"clients_{n}": _phase(srv, n, seconds, n_commands if n else 0) for n in WS_CLIENTS}
        phases |= {f"foxglove_{n}": _fox_phase(srv, n, seconds) for n in FOXGLOVE_CLIENTS}
        with Probe(srv.base, srv.proc.pid) as probe:
            conn = asyncio.run(_connections(srv.base.replace("http", "ws") + "/ws", connections, min(10.0, seconds)))
        phases["connections"] = {**conn, **probe.figures()}
        speed = speed_max(srv.base)
        scheduling = probe.state.get("loop_scheduling")
        where = "process" if probe.state.get("loop_process") else "thread"
        t0 = time.perf_counter()
        srv.proc.send_signal(signal.SIGTERM)
        srv.proc.wait(30)
        shutdown = time.perf_counter() - t0
    phases |= flood.flood_phases(min(30.0, seconds), Probe)
    base0 = phases["clients_0"]
    for key, n in [(f"clients_{n}", n) for n in WS_CLIENTS[1:]] + [(f"foxglove_{n}", n) for n in FOXGLOVE_CLIENTS]:
        p = phases[key]
        p["server_cpu_ms_per_s_per_client"] = (p["server_cpu_ms_per_s"] - base0["server_cpu_ms_per_s"]) / n
        p["lateness_p99_ratio_vs_none"] = p["lateness_p99_ms"] / base0["lateness_p99_ms"]
    for n in FOXGLOVE_CLIENTS:
        p = phases[f"foxglove_{n}"]
        p["lateness_p99_ratio_vs_ws"] = p["lateness_p99_ms"] / phases[f"clients_{n}"]["lateness_p99_ms"]
    c10 = phases["clients_10"]
    return {
        **phases,
        "loop": where,
        "loop_scheduling": scheduling,
        **speed,
        "shutdown_s": shutdown,
        "targets": TARGETS,
        "meets_targets": bool(
            c10["lateness_p99_ms"] < TARGETS["lateness_p99_ms"]
            and c10["lateness_max_without_steal_ms"] < TARGETS["lateness_max_ms"]
            and phases["connections"]["lateness_p99_ms"] < TARGETS["lateness_p99_ms"]
            and (c10["round_trip_p99_without_steal_ms"] or 0.0) < TARGETS["round_trip_p99_ms"]
            and shutdown < TARGETS["shutdown_s"]
            and speed["speed_max_ratio"] >= TARGETS["speed_max_ratio"]
        ),
    }


def _or(v, fmt: str = ".1f") -> str:
    return "-" if v is None else format(v, fmt)


def _lat(p: dict) -> str:
    return f"lateness {lateness_text(p)}"


def lateness_text(p: dict) -> str:
    """p50 / p99 / max, and the max away from the hypervisor's steal (the max target's figure)."""
    clear = p.get("lateness_max_without_steal_ms")
    return (
        f"p50 {p['lateness_p50_ms']:.2f} / p99 {p['lateness_p99_ms']:.2f} / max {p['lateness_max_ms']:.1f} ms "
        f"(max away from steal {_or(clear)} ms; "
        f"host steal {p.get('host_steal_ms_per_s', 0.0):.1f} ms/s)"
    ) + _worst_late_block(p.get("late_blocks") or [])


def _worst_late_block(events: list[dict]) -> str:
    """Where the worst late block's time went (its ``late_block`` event), if the phase had one."""
    if not events:
        return ""
    e = max(events, key=lambda e: e["late_ms"])
    return (
        f" [worst late block of {len(events)}: {e['late_ms']:.0f} ms late, cpu {e['cpu_ms']:.1f}, "
        f"waiting for a CPU {e['cpu_wait_ms']:.1f}, other {e['other_ms']:.1f} ms, sleeps {e['sleeps']}, "
        f"page faults {e['page_faults']}, steal {e['steal_ms']:.1f} ms]"
    )


def format_bench_server(d: dict) -> str:
    lines = [
        f"stribeck serve at x1, NFL tracking, loop in a {d['loop']} ({d['loop_scheduling']}); clients in another "
        f"process; lateness over every block (targets: p99 < 2 ms, max < 10 ms away from the hypervisor's steal; "
        f"round trip p99 < 20 ms without steal)"
    ]
    for n in WS_CLIENTS:
        p = d[f"clients_{n}"]
        extra = "baseline"
        if n:
            extra = (
                f"round trip p50 {p['round_trip_p50_ms']:.1f} / p99 {p['round_trip_p99_ms']:.1f} ms "
                f"(p99 {_or(p['round_trip_p99_without_steal_ms'])} ms over the "
                f"{p['round_trips'] - p['round_trips_with_steal']} of {p['round_trips']} without steal), "
                f"{p['frames_per_s_per_client']:.1f} frames/s and {p['bytes_per_s_per_client'] / 1e3:.0f} kB/s "
                f"per client, {p['server_cpu_ms_per_s_per_client']:.1f} ms/s of server CPU per client, "
                f"p99 {p['lateness_p99_ratio_vs_none']:.2f}x the baseline's"
            )
        lines.append(
            f"  {n:2d} clients ({p['lateness_blocks']} blocks): {_lat(p)}; server CPU "
            f"{p['server_cpu_ms_per_s']:.0f} ms/s; {extra}"
        )
    for n in FOXGLOVE_CLIENTS:
        p = d[f"foxglove_{n}"]
        lines.append(
            f"  {n:2d} Foxglove clients, all channels ({p['lateness_blocks']} blocks): {_lat(p)}; server CPU "
            f"{p['server_cpu_ms_per_s']:.0f} ms/s, {p['server_cpu_ms_per_s_per_client']:.1f} ms/s per client; "
            f"{p['messages_per_s_per_client']:.0f} messages/s and {p['bytes_per_s_per_client'] / 1e3:.0f} kB/s "
            f"per client; p99 {p['lateness_p99_ratio_vs_ws']:.2f}x that of {n} websocket clients"
        )
    lines += [flood.format_flood(d[f"flood_{k}"], _lat(d[f"flood_{k}"])) for k in ("ws", "http")]
    c = d["connections"]
    lines.append(
        f"  {c['attempted']} connections at once: {c['watched']} watched, {c['refused_1013']} closed with 1013, "
        f"{c['failed']} failed; {_lat(c)}"
    )
    lines.append(
        f"  speed max: {d['speed_max_steps_per_s'] / 1e6:.2f} M steps/s against {d['headless_steps_per_s'] / 1e6:.2f} "
        f"headless ({d['speed_max_ratio']:.2f}, the median of {len(d['speed_max_pairs_steps_per_s'])} alternations; "
        f"target >= 0.5); shutdown {d['shutdown_s']:.2f} s; "
        f"targets met: {d['meets_targets']}"
    )
    return "\n".join(lines)
