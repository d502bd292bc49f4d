"""TRACE captures against a real server, read back with the mcap library."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import numpy as np
import pytest
from exportcheck import check_mat, check_mf4
from mcapcheck import check_structure
from serverutil import app_of, running_server, wait_state

from stribeck.bench.subprocess_server import serve_process
from stribeck.core.recording.csv_io import read_csv
from stribeck.core.recording.mcap_read import info, read_recording
from stribeck.core.recording.mcap_recover import recover
from stribeck.core.trace import Trace

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = Path(__file__).parent / "data" / "golden.mcap"


@pytest.fixture
def srv(tmp_path):
    with running_server(tmp_path) as (base, server):
        yield base, server, tmp_path / "recordings"


def arm(base, **kw):
    r = httpx.post(f"{base}/api/captures", json=kw)
    assert r.status_code == 200, r.text
    return r.json()["id"]


def finished(base, cid, timeout_s=60):
    def over(s):
        return any(c["id"] == cid and c["state"] in ("done", "failed") for c in s["captures"])

    wait_state(base, over, timeout_s=timeout_s)
    return httpx.get(f"{base}/api/captures/{cid}").json()


def full_rate(server) -> Trace:
    blocks, _ = app_of(server).state.hub.since(0)
    return Trace.concat([tr for _, tr in blocks])


def test_golden_file_reads_back():
    check_structure(GOLDEN)
    rec = read_recording(GOLDEN)
    assert len(rec.trace) == 100
    assert np.allclose(rec.trace["u"], np.sin(np.arange(100) / 10.0))
    assert rec.params == [{"t": 0.005, "name": "gains.pid.kp", "old": 0.01, "new": 0.02, "who": "rest"}]
    assert rec.events[0]["kind"] == "trigger"
    assert json.loads(rec.attachments["params.json"]) == {"gains": {"pid": {"kp": 0.01}}}
    i = info(GOLDEN)
    assert i["samples"] == 100 and i["label"] == "golden" and not i["recovered"]
    assert {t["topic"]: t["schema"] for t in i["topics"]} == {
        "/rig/state": "stribeck.RigState",
        "/params": "stribeck.ParamChange",
        "/events": "stribeck.Event",
    }


@pytest.mark.slow
def test_ten_second_full_rate_capture_holds_exactly_100000_samples(srv):
    base, _, folder = srv
    httpx.post(f"{base}/api/mode", json={"mode": "track", "controller": "nfl"})
    cid = arm(base, length_s=10.0, label="full")
    c = finished(base, cid, timeout_s=60)
    assert c["state"] == "done", c
    path = folder / c["recording"]
    s = check_structure(path)
    rec = read_recording(path)
    t = rec.trace["t"]
    assert len(t) == 100_000
    assert np.allclose(np.diff(t), 1e-4, atol=1e-9)  # in order, none missing
    assert set(rec.trace.signals) == {"t", "u", "omega", "omega_ref", "theta", "x", "i", "friction_hat"}
    assert s["channels"]["/rig/state"].message_encoding == "json"
    meta = rec.metadata["stribeck.recording"]
    assert meta["rig"]["dt_s"] == 1e-4 and meta["controller"] == "nfl" and meta["gains"]["nfl"]["kp"] == 1000.0
    assert meta["network"]["W1"][2][1] == 11308.0 and meta["software"].startswith("stribeck")
    assert "gains" in json.loads(rec.attachments["params.json"])
    with open(path, "rb") as f:
        from mcap.reader import make_reader

        assert make_reader(f).get_header().library.startswith("stribeck")


def test_decimated_pretrigger_level_capture(srv):
    base, server, folder = srv
    cid = arm(
        base,
        signals=["omega", "u"],
        decimation=10,
        length_s=0.5,
        pretrigger_s=0.1,
        trigger={"kind": "level", "signal": "omega", "level": 6.0, "edge": "rising"},
        label="lvl",
    )
    httpx.post(f"{base}/api/mode", json={"mode": "track", "controller": "pid"})
    c = finished(base, cid)
    assert c["state"] == "done", c
    rec = read_recording(folder / c["recording"])
    full = full_rate(server)
    k = np.round(full["t"] / 1e-4).astype(int)
    kt = round(c["trigger_s"] / 1e-4)
    j = int(np.flatnonzero(k == kt)[0])
    w = full["omega"]
    assert w[j - 1] < 6.0 <= w[j]  # the trigger sample is where the level was crossed
    assert not np.any((w[: j - 1] < 6.0) & (w[1:j] >= 6.0) & (k[1:j] > k[0]))  # and it was the first crossing
    assert len(rec.trace) == 500  # 0.5 s at 1 kHz
    start = j - 1000  # 0.1 s of pre-trigger
    assert rec.trace["t"][0] == pytest.approx(full["t"][start])
    means = full["omega"][start : start + 5000].reshape(-1, 10).mean(axis=1)
    assert np.allclose(rec.trace["omega"], means, rtol=1e-12, atol=1e-12)  # interval means, not point samples
    assert rec.events[0]["kind"] == "trigger" and rec.events[0]["t"] == pytest.approx(c["trigger_s"])


def test_mode_and_cycle_triggers_repeat_and_param_log(srv):
    base, _, folder = srv
    # 2 s of track: room for the PATCH that follows the mode change on a loaded machine
    m = arm(base, signals=["omega"], length_s=2.0, trigger={"kind": "mode", "to": "track"}, label="mode")
    cy = arm(base, signals=["omega"], length_s=0.1, trigger={"kind": "cycle"}, repeat=2, label="cyc")
    time.sleep(0.2)
    r = httpx.post(f"{base}/api/mode", json={"mode": "track", "controller": "nfl"}).json()
    httpx.patch(f"{base}/api/params", json={"gains": {"nfl": {"kv": 480.0}}})
    cm = finished(base, m)
    assert cm["trigger_s"] == pytest.approx(r["applied_at_s"])
    assert read_recording(folder / cm["recording"]).params[0]["new"] == 480.0
    cc = finished(base, cy, timeout_s=30)
    assert cc["state"] == "done" and len(cc["recordings"]) == 2
    period = 2 * np.pi / 2.5
    for name in cc["recordings"]:
        t0 = read_recording(folder / name).trace["t"][0] - r["applied_at_s"]
        assert abs(t0 / period - round(t0 / period)) * period < 2e-4  # each starts a cycle


def test_recordings_api_download_csv_delete(srv):
    base, _, folder = srv
    c = finished(base, arm(base, length_s=0.3, label="api"))
    listing = httpx.get(f"{base}/api/recordings").json()
    (entry,) = [e for e in listing if e["name"] == c["recording"]]
    assert entry["samples"] == 3000 and entry["label"] == "api" and entry["size_bytes"] > 0
    assert entry["duration_s"] == pytest.approx(0.2999, abs=1e-6) and entry["created"]
    assert {t["topic"] for t in entry["topics"]} == {"/rig/state", "/params", "/events"}
    r = httpx.get(f"{base}/api/recordings/{c['recording']}")
    assert r.content == (folder / c["recording"]).read_bytes()
    r = httpx.get(f"{base}/api/recordings/{c['recording']}?format=csv")
    assert r.status_code == 200
    csv_path = folder.parent / "x.csv"
    csv_path.write_text(r.text)
    back = read_csv(csv_path)
    rec = read_recording(folder / c["recording"])
    assert list(back.signals)[:7] == ["t", "u", "omega", "theta", "x", "i", "omega_ref"]
    for k in rec.trace.signals:
        assert np.allclose(back[k], rec.trace[k], rtol=1e-9, atol=1e-12), k
    assert back.meta["source"] == "sim"
    for fmt, check in (("mf4", check_mf4), ("mat", check_mat)):  # a capture's parameter changes and metadata
        r = httpx.get(f"{base}/api/recordings/{c['recording']}?format={fmt}")
        assert r.status_code == 200 and r.headers["content-disposition"].endswith(f'.{fmt}"')
        (folder.parent / f"x.{fmt}").write_bytes(r.content)
        check(folder.parent / f"x.{fmt}", rec)
    assert httpx.get(f"{base}/api/recordings/{c['recording']}?format=xlsx").status_code == 422
    assert httpx.delete(f"{base}/api/recordings/{c['recording']}").status_code == 200
    assert not (folder / c["recording"]).exists()


def test_no_request_reaches_outside_the_recordings_folder(srv, tmp_path):
    base, _, folder = srv
    secret = tmp_path / "secret.mcap"
    secret.write_bytes(GOLDEN.read_bytes())
    (folder / "link.mcap").symlink_to(secret)
    for name in [
        "..%2Fsecret.mcap",
        "%2e%2e%2fsecret.mcap",
        "..",
        "../secret.mcap",
        "/etc/passwd",
        "%2Fetc%2Fpasswd",
        "link.mcap",
        "..%5Csecret.mcap",
        "secret.mcap%00.mcap",
        "nosuch.mcap",
    ]:
        for method in ("GET", "DELETE"):
            r = httpx.request(method, f"{base}/api/recordings/{name}")
            assert r.status_code in (400, 404, 422), (method, name, r.status_code)
    assert secret.exists() and (folder / "link.mcap").is_symlink()
    assert all(e["name"] != "link.mcap" for e in httpx.get(f"{base}/api/recordings").json())


def test_foreign_and_truncated_files_get_clear_errors(srv):
    base, _, folder = srv
    (folder / "foreign.mcap").write_bytes(b"PK\x03\x04 not an mcap at all")
    (folder / "cut.mcap").write_bytes(GOLDEN.read_bytes()[:2000])
    listing = {e["name"]: e for e in httpx.get(f"{base}/api/recordings").json()}
    assert "error" in listing["foreign.mcap"] and "error" in listing["cut.mcap"]
    for name in ("foreign.mcap", "cut.mcap"):
        for fmt in ("csv", "mf4", "mat"):
            r = httpx.get(f"{base}/api/recordings/{name}?format={fmt}")
            assert r.status_code == 422 and r.json()["detail"], (name, fmt)
    assert httpx.get(f"{base}/api/state").json()["error"] is None


def test_bad_capture_requests_are_refused(srv):
    base, _, _ = srv
    for body in [
        {"signals": []},
        {"signals": ["omega", "omega"]},
        {"signals": ["torque"]},
        {"length_s": -1},
        {"length_s": float("inf")},
        {"pretrigger_s": 5, "length_s": 1},
        {"decimation": 0},
        {"trigger": {"kind": "level", "signal": "omega"}},
        {"trigger": {"kind": "when"}},
        {"label": "../x"},
        {"repeat": 0},
    ]:
        r = httpx.post(f"{base}/api/captures", content=json.dumps(body), headers={"content-type": "application/json"})
        assert r.status_code == 422, body
    assert httpx.get(f"{base}/api/captures").json() == []


def test_a_writer_that_cannot_keep_up_fails_loudly(tmp_path):
    with running_server(tmp_path, speed="max") as (base, _):
        cid = arm(base, length_s=3000.0, label="toofast")  # ~100x the rate the writer sustains
        c = finished(base, cid, timeout_s=90)
        assert c["state"] == "failed" and "samples lost" in c["reason"] and c["samples_lost"] > 0
        assert httpx.get(f"{base}/api/state").json()["sim_time_s"] > 0
        # the engine fails the capture the moment the writer's queue is full; the file it kept
        # is named when the writer answers the abort (a moment later on a loaded machine)
        wait_state(base, lambda s: any(x["id"] == cid and x["recording"] for x in s["captures"]), timeout_s=30)
        c = httpx.get(f"{base}/api/captures/{cid}").json()
        path = tmp_path / "recordings" / c["recording"] if c["recording"] else None
    assert path is not None
    check_structure(path)  # the file is closed readable, with the failure in its events
    rec = read_recording(path)
    assert rec.events[-1]["kind"] == "capture_failed"
    # what was lost and what was queued add up to the capture's length; the file holds at most what was queued
    queued = c["samples_per_file"] - c["samples_lost"]
    assert 0 < len(rec.trace) <= queued < c["samples_per_file"]


@pytest.mark.slow
def test_sigkill_during_capture_then_restart_recovers(tmp_path):
    rec_dir = tmp_path / "recordings"
    with serve_process(folder=tmp_path) as srv:
        cid = arm(srv.base, length_s=60.0, label="crash")
        st = wait_state(srv.base, lambda s: s["captures"][0]["state"] in ("triggered", "writing"))
        trigger = st["captures"][0]["trigger_s"]
        time.sleep(3.0)
        t_kill = httpx.get(f"{srv.base}/api/state").json()["sim_time_s"]
        os.kill(srv.proc.pid, signal.SIGKILL)
        srv.proc.wait(10)
    assert list(rec_dir.glob("*.mcap.part")), "the capture was cut short"
    with serve_process(folder=tmp_path) as srv:  # the next start recovers it
        (entry,) = httpx.get(f"{srv.base}/api/recordings").json()
        assert entry["recovered"] is True
        samples = entry["samples"]
        assert samples >= (t_kill - trigger - 1.2) / 1e-4, (samples, t_kill, trigger)
        assert samples <= (t_kill - trigger + 0.5) / 1e-4
        assert cid == 1
    assert not list(rec_dir.glob("*.part"))
    path = next(rec_dir.glob("*.mcap"))
    check_structure(path)
    out = subprocess.run(
        [sys.executable, "-m", "stribeck.cli", "trace", "info", str(path), "--json"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    )
    doc = json.loads(out.stdout)
    assert doc["recovered"] is True and doc["samples"] == samples
    t = read_recording(path).trace["t"]
    assert np.allclose(np.diff(t), 1e-4, atol=1e-9)  # what was kept is whole and in order


def test_recover_keeps_complete_chunks(tmp_path):
    data = GOLDEN.read_bytes()
    cut = tmp_path / "cut.mcap.part"
    cut.write_bytes(data[: len(data) // 2])
    n = recover(cut, tmp_path / "cut.mcap")
    check_structure(tmp_path / "cut.mcap")
    assert 0 <= n <= 100 and info(tmp_path / "cut.mcap")["recovered"]


def test_trace_cli_info_and_export(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "stribeck.cli", "trace", "info", str(GOLDEN)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert "100 samples" in out and "/rig/state" in out
    csv = tmp_path / "g.csv"
    subprocess.run(
        [sys.executable, "-m", "stribeck.cli", "trace", "export", str(GOLDEN), "--csv", "--out", str(csv)],
        cwd=ROOT,
        check=True,
        capture_output=True,
    )
    back = read_csv(csv)
    assert np.allclose(back["omega"], np.arange(100) * 0.5)
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"nope")
    p = subprocess.run(
        [sys.executable, "-m", "stribeck.cli", "trace", "info", str(bad)], cwd=ROOT, capture_output=True, text=True
    )
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "not an MCAP" in p.stderr
