"""A clean stop of ``stribeck serve``, by SIGTERM (a service manager) or SIGINT to its group
(Ctrl-C), after a trip and after a failed writer, with a capture open: it exits 0, leaks no
semaphore, leaves no process behind, and leaves no ``.part`` the next start does not recover."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
from serverutil import wait_state

from stribeck.bench import procstat
from stribeck.bench.subprocess_server import free_port

ROOT = Path(__file__).resolve().parents[1]


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _stopped_clean(rc: int, log: Path, pids: list[int]) -> None:
    """The server exited 0, its log names no leaked resource, and none of ``pids`` outlives it."""
    err = log.read_text()
    assert rc == 0, err
    assert "leaked" not in err and "resource_tracker" not in err, err
    deadline = time.monotonic() + 5
    while any(_alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not [p for p in pids if _alive(p)], "processes left behind"


def _serve(folder: Path, log: Path) -> tuple[subprocess.Popen, str]:
    port = free_port()
    cmd = [sys.executable, "-m", "stribeck.cli", "serve", "--no-panel", "--port", str(port)]
    cmd += ["--foxglove-port", str(free_port())]  # its threads must stop with the rest
    cmd += ["--recordings", str(folder / "recordings"), "--paramsets", str(folder / "paramsets")]
    with log.open("w") as err:  # the child keeps its own copy of the descriptor
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=err, start_new_session=True)
    base = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 60
    while True:
        try:
            httpx.get(f"{base}/api/state", timeout=1).raise_for_status()
            return proc, base
        except httpx.HTTPError:
            assert proc.poll() is None, log.read_text()
            assert time.monotonic() < deadline, "the server did not start"
            time.sleep(0.2)


@pytest.mark.parametrize("how", ["sigterm-after-a-trip", "sigint-after-a-failed-writer"])
def test_a_stop_is_clean(tmp_path, how):
    log = tmp_path / "stderr.txt"
    proc, base = _serve(tmp_path, log)
    try:
        if how.startswith("sigterm"):
            httpx.patch(f"{base}/api/params", json={"limits": {"overspeed_rps": 5.0}}).raise_for_status()
            httpx.post(f"{base}/api/mode", json={"mode": "track", "controller": "nfl"}).raise_for_status()
            wait_state(base, lambda s: s["trip"] is not None, timeout_s=60)
        else:
            httpx.post(f"{base}/api/captures", json={"signals": ["omega"], "length_s": 30}).raise_for_status()
            st = wait_state(base, lambda s: s["captures"][0]["state"] == "writing")
            os.kill(st["writer_pid"], signal.SIGKILL)
            wait_state(base, lambda s: s["captures"][0]["state"] == "failed" and s["writer_restarts"] == 1)
        r = httpx.post(f"{base}/api/captures", json={"signals": ["omega", "u"], "length_s": 60, "label": "open"})
        r.raise_for_status()
        wait_state(base, lambda s: s["captures"][-1]["state"] == "writing", timeout_s=30)
        pids = procstat.tree(proc.pid)
        assert len(pids) >= 3, pids  # the server, its loop process, the capture writer
        time.sleep(0.5)
        if how.startswith("sigterm"):
            proc.send_signal(signal.SIGTERM)
        else:
            os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C in a terminal does
        rc = proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
    _stopped_clean(rc, log, pids)
    rec = tmp_path / "recordings"
    assert not list(rec.glob("*.part")), "the open capture was closed readable at the stop"
    from stribeck.core.recording.mcap_read import read_recording

    for path in rec.glob("*.mcap"):
        read_recording(path)


def test_a_killed_server_takes_its_helpers_with_it(tmp_path):
    """SIGKILL leaves the server no time to stop anything: the loop process, the capture writer
    and a running diagnosis's worker end by PR_SET_PDEATHSIG, not by the server's care."""
    from stribeck.core.recording.csv_io import write_csv
    from stribeck.core.recording.record import record
    from stribeck.core.standin import Standin, make_effect

    (tmp_path / "recordings").mkdir()
    tr = record("gap-probe", Standin.unit((make_effect("cogging"),), seed=3), seed=3)
    write_csv(tr, tmp_path / "recordings" / "cogging.csv", tr.meta)
    proc, base = _serve(tmp_path, tmp_path / "stderr.txt")
    try:
        job = httpx.post(f"{base}/api/diagnoses", json={"recording": "cogging.csv"}).json()
        deadline = time.monotonic() + 60
        while (j := httpx.get(f"{base}/api/diagnoses/{job['id']}").json())["worker_pid"] is None:
            assert time.monotonic() < deadline, "the job never started its worker"
            time.sleep(0.05)
        pids = procstat.tree(proc.pid)
        assert j["worker_pid"] in pids and len(pids) >= 4, pids  # server, loop, writer, diagnosis
        proc.kill()
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    deadline = time.monotonic() + 10
    while any(_alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    left = {p: Path(f"/proc/{p}/cmdline").read_bytes()[:200] for p in pids if _alive(p)}
    assert not left, f"helpers outlived the killed server: {left}"


@pytest.mark.slow
def test_a_stop_during_a_diagnosis_leaks_nothing(tmp_path):
    """SIGTERM while a diagnosis job runs: the worker goes with the server, and nothing it
    made is left with the resource tracker (its progress bars' lock was a multiprocessing one,
    reported as a leaked semaphore at every such stop)."""
    from stribeck.core.recording.csv_io import write_csv
    from stribeck.core.recording.record import record
    from stribeck.core.standin import Standin, make_effect

    tr = record("gap-probe", Standin.unit((make_effect("cogging"),), seed=3), seed=3)
    (tmp_path / "recordings").mkdir()
    write_csv(tr, tmp_path / "recordings" / "cogging.csv", tr.meta)
    log = tmp_path / "stderr.txt"
    proc, base = _serve(tmp_path, log)
    try:
        job = httpx.post(f"{base}/api/diagnoses", json={"recording": "cogging.csv"}).json()["id"]
        deadline = time.monotonic() + 240
        # into the nominal model's run on the null recording, where its progress bar is made
        while (j := httpx.get(f"{base}/api/diagnoses/{job}").json())["progress"] < 0.45:
            assert j["state"] in ("queued", "running") and time.monotonic() < deadline, j
            time.sleep(0.2)
        time.sleep(1.0)
        worker = j["worker_pid"]
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
    _stopped_clean(rc, log, [worker])


@pytest.mark.slow
def test_a_traced_server_says_where_its_memory_grew(tmp_path):
    """A first SIGUSR2 (the soak's --trace-memory) starts tracemalloc, a second writes what was
    allocated since and is still held, with the traced total; the server serves on and stops
    clean."""
    from stribeck.bench.soak import _memory_growth
    from stribeck.bench.subprocess_server import serve_process

    with serve_process(folder=tmp_path) as srv:
        os.kill(srv.proc.pid, signal.SIGUSR2)
        deadline = time.monotonic() + 30
        while "tracemalloc: started" not in (tmp_path / "server.log").read_text():
            assert time.monotonic() < deadline, "not started"
            time.sleep(0.2)
        for _ in range(20):  # something to allocate
            httpx.get(f"{srv.base}/api/state").raise_for_status()
        lines = _memory_growth(srv)
        assert lines[-1].startswith("tracemalloc: traced ") and " MB now, " in lines[-1], lines
        assert any(" MB (" in ln and " blocks) " in ln and ".py:" in ln for ln in lines[:-1]), lines
        httpx.get(f"{srv.base}/api/state").raise_for_status()
    assert srv.proc.returncode == 0, (tmp_path / "server.log").read_text()[-2000:]
