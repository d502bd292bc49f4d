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

from core.experiments.track import track
from core.recording.mcap_io import TraceWriter, info
from server.subprocess_server import serve_process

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


def bench_capture(duration_s: float = 20.0) -> dict:
    w = writer_throughput()
    live = live_capture(duration_s)
    return {
        **w,
        "live": live,
        "targets": {"writer_vs_full_rate": 3.0, "samples_lost": 0},
        "meets_targets": bool(w["writer_vs_full_rate"] >= 3.0 and live["samples_lost"] == 0),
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
            f"targets (writer >= 3x full rate, no sample lost) met: {d['meets_targets']}",
        ]
    )
