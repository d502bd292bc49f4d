"""``stribeck bench-capture``: what the capture writer sustains, bytes per sample, and the
loop's lateness during a live full-rate capture (against the same server without one)."""

from __future__ import annotations

import math
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np
import orjson

from stribeck.bench.subprocess_server import serve_process
from stribeck.core.experiments.track import track
from stribeck.core.recording.mcap_read import info
from stribeck.core.recording.mcap_write import TraceWriter
from stribeck.server.capture.engine import FINISHED

FULL_RATE_HZ = 1e4
SIGNALS = ["u", "omega", "omega_ref", "theta", "x", "i", "friction_hat"]


def writer_throughput(seconds_of_data: float = 20.0) -> dict:
    """The writer alone on a real NFL tracking trace, in 5 ms blocks as the server sends it."""
    cycles = math.ceil(seconds_of_data / (2 * math.pi / 2.5))
    tr = track("nfl", cycles=cycles).trace
    n = int(seconds_of_data * FULL_RATE_HZ)
    t_ns = np.round(tr["t"][:n] * 1e9).astype(np.int64)
    cols = {k: tr[k][:n] for k in SIGNALS}
    path = Path(tempfile.mkdtemp()) / "bench.mcap"
    t0 = time.perf_counter()
    w = TraceWriter(path, SIGNALS, {"bench": "writer"})
    for j in range(0, n, 50):
        w.write_samples(t_ns[j : j + 50], {k: v[j : j + 50] for k, v in cols.items()})
    w.finish()
    wall = time.perf_counter() - t0
    # baseline in the same run: encoding the same samples as JSON only, no MCAP
    t0 = time.perf_counter()
    rows = np.column_stack([t_ns * 1e-9, *cols.values()]).tolist()
    names = ["t", *SIGNALS]
    for r in rows:
        orjson.dumps(dict(zip(names, r, strict=True)))
    enc = time.perf_counter() - t0
    size = path.stat().st_size
    path.unlink()
    return {
        "samples": n,
        "writer_samples_per_s": n / wall,
        "writer_vs_full_rate": n / wall / FULL_RATE_HZ,
        "json_only_samples_per_s": n / enc,
        "bytes_per_sample": size / n,
    }


def live_capture(duration_s: float) -> dict:
    c, rec = None, {"samples": 0}
    with serve_process() as srv, httpx.Client(base_url=srv.base) as http:
        http.post("/api/mode", json={"mode": "track", "controller": "nfl"})
        time.sleep(10.5)  # the lateness window is the last 2000 blocks = 10 s
        before = http.get("/api/state").json()["lateness_p99_ms"]
        cid = http.post("/api/captures", json={"signals": SIGNALS, "length_s": duration_s}).json()["id"]
        p99s = []
        deadline = time.monotonic() + duration_s + 60
        while time.monotonic() < deadline:
            time.sleep(min(10.0, duration_s / 2))
            st = http.get("/api/state").json()
            p99s.append(st["lateness_p99_ms"])
            c = next(x for x in st["captures"] if x["id"] == cid)
            if c["state"] in ("done", "failed"):
                break
        rtf = st["realtime_factor"]
        if c and c["recording"]:
            rec = info(srv.folder / "recordings" / c["recording"])
    expected = round(duration_s * FULL_RATE_HZ)
    return {
        "duration_s": duration_s,
        "state": c["state"] if c else None,
        "samples_expected": expected,
        "samples_in_file": rec["samples"],
        "samples_lost": expected - rec["samples"],
        "lateness_p99_ms_without_capture": before,
        "lateness_p99_ms_during_capture": max(p99s) if p99s else None,
        "realtime_factor": rtf,
    }


END_TARGET_S = 2.0
"""a capture reaches its terminal state within this of its last sample or its fault [s]"""


def _terminal(http, cid: int, since: float, timeout_s: float = 60.0) -> tuple[dict, float]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        c = http.get(f"/api/captures/{cid}").json()
        if c["state"] in FINISHED:
            return c, time.monotonic() - since
        time.sleep(0.01)
    return c, float("inf")


def _writing(http, cid: int) -> None:
    deadline = time.monotonic() + 30
    while http.get(f"/api/captures/{cid}").json()["state"] != "writing" and time.monotonic() < deadline:
        time.sleep(0.01)


def faults() -> dict:
    """Seconds from the end of a capture (its last sample), or from a fault, to its terminal
    state: a normal end, the writer killed, the folder removed, a full disk (a 256 KiB tmpfs,
    where this may mount one)."""
    import os
    import shutil
    import signal
    import subprocess

    out = {}
    with serve_process() as srv, httpx.Client(base_url=srv.base) as http:
        rec = srv.folder / "recordings"
        sig = {"signals": ["omega", "omega_ref", "u", "x"]}
        cid = http.post("/api/captures", json={**sig, "length_s": 2.0}).json()["id"]
        _writing(http, cid)
        c, s = _terminal(http, cid, time.monotonic() + 2.0)  # its last sample: 2 s of x1 after it starts
        out["normal end"] = {"state": c["state"], "s": max(0.0, s)}
        cid = http.post("/api/captures", json={**sig, "length_s": 10.0}).json()["id"]
        _writing(http, cid)
        time.sleep(1.0)
        os.kill(http.get("/api/state").json()["writer_pid"], signal.SIGKILL)
        c, s = _terminal(http, cid, time.monotonic())
        out["writer killed"] = {"state": c["state"], "s": s}
        cid = http.post("/api/captures", json={**sig, "length_s": 10.0}).json()["id"]
        _writing(http, cid)
        time.sleep(1.0)
        shutil.rmtree(rec)
        c, s = _terminal(http, cid, time.monotonic())
        out["folder removed"] = {"state": c["state"], "s": s}
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(rec)], capture_output=True)
        if r.returncode == 0:
            try:
                cid = http.post("/api/captures", json={**sig, "length_s": 10.0}).json()["id"]
                grew, size, deadline = None, 0, time.monotonic() + 60
                while time.monotonic() < deadline:  # the disk filled when the file last grew
                    now_size = sum(p.stat().st_size for p in rec.glob("*.part"))
                    if now_size > size:
                        grew, size = time.monotonic(), now_size
                    c = http.get(f"/api/captures/{cid}").json()
                    if c["state"] in FINISHED:
                        break
                    time.sleep(0.002)
                end = time.monotonic()
                out["disk full"] = {"state": c["state"], "s": end - grew if grew is not None else float("nan")}
            finally:
                subprocess.run(["umount", "-l", str(rec)], capture_output=True)
    return out


def bench_capture(duration_s: float = 20.0) -> dict:
    w = writer_throughput()
    live = live_capture(duration_s)
    f = faults()
    worst = max(v["s"] for v in f.values())
    return {
        **w,
        "live": live,
        "faults": f,
        "targets": {"writer_vs_full_rate": 3.0, "samples_lost": 0, "end_s": END_TARGET_S},
        "meets_targets": bool(w["writer_vs_full_rate"] >= 3.0 and live["samples_lost"] == 0 and worst < END_TARGET_S),
    }


def format_bench_capture(d: dict) -> str:
    live = d["live"]
    return "\n".join(
        [
            f"writer: {d['writer_samples_per_s']:.0f} samples/s = {d['writer_vs_full_rate']:.1f}x the full 10 kHz rate "
            f"(JSON encoding alone: {d['json_only_samples_per_s']:.0f}/s); {d['bytes_per_sample']:.1f} bytes/sample "
            "with zstd",
            f"live full-rate capture of {live['duration_s']:.0f} s at x1: {live['state']}, "
            f"{live['samples_in_file']} of {live['samples_expected']} samples ({live['samples_lost']} lost); "
            "loop lateness p99 "
            f"{live['lateness_p99_ms_during_capture']:.3f} ms during, {live['lateness_p99_ms_without_capture']:.3f} ms "
            f"without; real-time factor {live['realtime_factor']:.3f}",
            "a capture's terminal state, seconds after its last sample or its fault: "
            + ", ".join(f"{k} {v['s']:.2f} s ({v['state']})" for k, v in d["faults"].items()),
            f"targets (writer >= 3x full rate, no sample lost, every capture ended within {END_TARGET_S:g} s) met: "
            f"{d['meets_targets']}",
        ]
    )
