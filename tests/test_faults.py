"""Faults of a capture, made for real: a full disk (a small tmpfs), the folder removed, the
folder read-only (a read-only remount), the writer killed, the server stopped (SIGSTOP) and
continued, the diagnosis worker killed. Every capture ends in a terminal state with a reason
a user can act on, what reached the disk is kept readable, and the server goes on."""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import time

import httpx
import pytest
from serverutil import running_server, wait_state

from stribeck.bench import procstat
from stribeck.bench.subprocess_server import serve_process
from stribeck.core.recording.mcap_read import JsonDecoderFactory, info, read_recording

TERMINAL = ("done", "failed", "cancelled")
SIGNALS = ["omega", "omega_ref", "u", "x"]


@contextlib.contextmanager
def tmpfs(path, size: str):
    """A real small file system at ``path`` (root only; the test skips where mounting is refused)."""
    path.mkdir(parents=True, exist_ok=True)
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)], capture_output=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({r.stderr.decode().strip() or 'not root'})")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], capture_output=True)


def arm(base, **kw) -> int:
    r = httpx.post(f"{base}/api/captures", json={"signals": SIGNALS, **kw})
    assert r.status_code == 200, r.text
    return r.json()["id"]


def ended(base, cid, timeout_s=60.0) -> dict:
    wait_state(
        base, lambda s: any(c["id"] == cid and c["state"] in TERMINAL for c in s["captures"]), timeout_s=timeout_s
    )
    return httpx.get(f"{base}/api/captures/{cid}").json()


def readable(path) -> int:
    """Samples of /rig/state, read back with the mcap library (and with ours)."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        n = sum(1 for _ in make_reader(f, decoder_factories=[JsonDecoderFactory()]).iter_decoded_messages("/rig/state"))
    assert len(read_recording(path).trace) == n
    return n


def test_full_disk_keeps_what_was_written_readable_and_says_so(tmp_path):
    rec = tmp_path / "recordings"
    with tmpfs(rec, "256k"), running_server(tmp_path) as (base, _):
        cid = arm(base, length_s=5.0, label="full")
        c = ended(base, cid)
        assert c["state"] == "failed", c
        assert c["reason"].startswith("no space left on device in recordings/"), c["reason"]
        assert "of 5.0 s written; kept as" in c["reason"], c["reason"]
        assert c["partial"] is True and c["recording"]
        path = rec / c["recording"]
        n = readable(path)
        assert 0 < n < 50_000
        assert c["samples_lost"] == 50_000 - n  # what did not reach the file, exactly
        assert not list(rec.glob("*.part"))
        (entry,) = httpx.get(f"{base}/api/recordings").json()
        assert entry["partial"] is True and entry["samples"] == n
        assert info(path)["metadata"]["stribeck.recovery"]["reason"].startswith("no space left")
        path.unlink()  # room again: the next capture works with the same writer
        c2 = ended(base, arm(base, length_s=0.2, label="after"))
        assert c2["state"] == "done" and c2["partial"] is False
        assert readable(rec / c2["recording"]) == 2000
        assert httpx.get(f"{base}/api/state").json()["writer_restarts"] == 0


def test_folder_removed_during_a_capture(tmp_path):
    rec = tmp_path / "recordings"
    with running_server(tmp_path) as (base, _):
        cid = arm(base, length_s=2.0, label="gone")
        wait_state(base, lambda s: s["captures"][0]["state"] == "writing")
        deadline = time.monotonic() + 10  # "writing" is the loop's word; the writer process opens the file
        while not list(rec.glob("*.part")):  # a moment later (seconds, on a loaded machine)
            assert time.monotonic() < deadline, "the writer never opened its file"
            time.sleep(0.01)
        time.sleep(0.3)
        shutil.rmtree(rec)
        c = ended(base, cid)
        assert c["state"] == "failed", c
        assert "the folder recordings/ was removed during the capture" in c["reason"], c["reason"]
        assert "(the folder was made again)" in c["reason"] and c["partial"] is True
        n = readable(rec / c["recording"])  # what the removed file held, copied out of it
        assert 0 < n <= 20_000 and c["samples_lost"] == 20_000 - n
        c2 = ended(base, arm(base, length_s=0.2, label="after"))
        assert c2["state"] == "done"


def test_read_only_folder_fails_the_capture_at_once(tmp_path):
    rec = tmp_path / "recordings"
    with tmpfs(rec, "16m"), running_server(tmp_path) as (base, _):
        cid = arm(base, length_s=1.0, label="ro", trigger={"kind": "mode", "to": "track"})
        r = subprocess.run(["mount", "-o", "remount,ro", str(rec)], capture_output=True)
        if r.returncode != 0:
            pytest.skip(f"cannot remount read-only: {r.stderr.decode().strip()}")
        httpx.post(f"{base}/api/mode", json={"mode": "track", "controller": "nfl"}).raise_for_status()
        c = ended(base, cid)
        assert c["state"] == "failed" and c["reason"].startswith("the folder recordings/ is read-only"), c
        assert c["samples_lost"] == 10_000 and c["partial"] is False
        subprocess.run(["mount", "-o", "remount,rw", str(rec)], check=True)
        c2 = ended(base, arm(base, length_s=0.2, label="rw-again"))
        assert c2["state"] == "done"


def test_writer_killed_mid_capture_is_replaced_and_the_file_recovered(tmp_path):
    rec = tmp_path / "recordings"
    with running_server(tmp_path) as (base, _):
        cid = arm(base, length_s=4.0, label="killed")
        st = wait_state(base, lambda s: s["captures"][0]["state"] == "writing")
        time.sleep(1.5)
        os.kill(st["writer_pid"], signal.SIGKILL)
        c = ended(base, cid)
        assert c["state"] == "failed", c
        assert c["reason"].startswith("the capture writer died (exit code -9"), c["reason"]
        if "recovering" in c["reason"]:  # failed at once; the new writer's recovery follows
            wait_state(base, lambda s: "kept as" in s["captures"][0]["reason"], timeout_s=60)
            c = httpx.get(f"{base}/api/captures/{cid}").json()
        assert c["partial"] is True
        n = readable(rec / c["recording"])
        assert 0 < n < 40_000 and c["samples_lost"] == 40_000 - n
        st = httpx.get(f"{base}/api/state").json()
        assert st["writer_restarts"] == 1
        c2 = ended(base, arm(base, length_s=0.2, label="next"))
        assert c2["state"] == "done" and readable(rec / c2["recording"]) == 2000
        assert not list(rec.glob("*.part"))


@pytest.mark.slow
def test_sigstop_for_two_seconds_resumes_at_real_time_and_records_the_stall(tmp_path):
    with serve_process(folder=tmp_path) as srv:
        base = srv.base
        cid = arm(base, length_s=6.0, label="stall")
        wait_state(base, lambda s: s["captures"][0]["state"] == "writing")
        time.sleep(1.0)
        pids = procstat.tree(srv.proc.pid)  # the server, its loop process and the writer: all stopped
        for pid in pids:
            os.kill(pid, signal.SIGSTOP)
        time.sleep(2.0)
        for pid in pids:
            os.kill(pid, signal.SIGCONT)
        s0, w0 = httpx.get(f"{base}/api/state").json()["sim_time_s"], time.perf_counter()
        time.sleep(1.0)
        s1, w1 = httpx.get(f"{base}/api/state").json()["sim_time_s"], time.perf_counter()
        assert s1 - s0 <= (w1 - w0) + 0.005 + 0.02, (s1 - s0, w1 - w0)  # no catch-up burst
        st = httpx.get(f"{base}/api/state").json()
        (stall,) = [e for e in st["events"] if e["kind"] == "stall"]
        assert 1.8 <= stall["length_s"] <= 3.0, stall
        c = ended(base, cid)
        assert c["state"] == "done", c
        events = read_recording(tmp_path / "recordings" / c["recording"]).events
        assert [e for e in events if e["kind"] == "stall"], events
