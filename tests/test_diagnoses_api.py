"""Diagnosis jobs over the API, on a real server: the same result as the command line, its
progress, its report, cancelling, the queue's bound, unknown ids."""

import contextlib
import json
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
from serverutil import running_server

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def cogging_csv(tmp_path_factory) -> Path:
    from stribeck.core.recording.csv_io import write_csv
    from stribeck.core.recording.record import record
    from stribeck.core.standin import Standin, make_effect

    tr = record("gap-probe", Standin.unit((make_effect("cogging"),), seed=3), seed=3)
    path = tmp_path_factory.mktemp("rec") / "cogging.csv"
    write_csv(tr, path, tr.meta)
    return path


@pytest.fixture
def srv(tmp_path, cogging_csv):
    (tmp_path / "recordings").mkdir()
    (tmp_path / "recordings" / "cogging.csv").write_bytes(cogging_csv.read_bytes())
    with running_server(tmp_path) as (base, _):
        yield base


def _strip(doc: dict) -> dict:
    return {k: v for k, v in doc.items() if k not in ("elapsed_s", "report")}


@pytest.mark.slow
def test_a_job_runs_reports_progress_and_matches_the_command_line(srv, cogging_csv):
    base = srv
    r = httpx.post(f"{base}/api/diagnoses", json={"recording": "cogging.csv"})
    assert r.status_code == 202, r.text
    job = r.json()
    assert job["state"] in ("queued", "running") and job["recording"] == "cogging.csv"
    seen = []
    deadline = time.monotonic() + 240
    while (j := httpx.get(f"{base}/api/diagnoses/{job['id']}").json())["state"] in ("queued", "running"):
        seen.append(j["progress"])
        assert time.monotonic() < deadline, "the job did not finish"
        time.sleep(0.3)
    assert j["state"] == "done", j
    assert seen == sorted(seen) and any(0 < p < 1 for p in seen), "progress rises"
    assert j["result"]["top_effect"] == "cogging"
    cli = subprocess.run(
        [sys.executable, "-m", "stribeck.cli", "diagnose", str(cogging_csv), "--json"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        check=True,
    )
    assert _strip(j["result"]) == _strip(json.loads(cli.stdout))
    pngs = [n for n in j["report"] if n.endswith(".png")]
    assert pngs, j["report"]
    fig = httpx.get(f"{base}/api/diagnoses/{job['id']}/report/{pngs[0]}")
    assert fig.status_code == 200 and fig.content[:8] == b"\x89PNG\r\n\x1a\n"
    assert httpx.get(f"{base}/api/diagnoses/{job['id']}/report/..%2Fetc").status_code == 404
    _compensate_from(base, job["id"])
    # a finished job is removed by DELETE
    assert httpx.delete(f"{base}/api/diagnoses/{job['id']}").status_code == 200
    assert httpx.get(f"{base}/api/diagnoses/{job['id']}").status_code == 404


def _compensate_from(base: str, job_id: int) -> None:
    """nfl_informed from the finished job, in one request: then the loop tracks with it."""
    refused = httpx.patch(f"{base}/api/params", json={"controller": "nfl_informed"})
    assert refused.status_code == 422 and "compensation from a diagnosis" in refused.text, refused.text
    assert httpx.post(f"{base}/api/diagnoses/999/compensate").status_code == 404
    r = httpx.post(f"{base}/api/diagnoses/{job_id}/compensate")
    assert r.status_code == 200, r.text
    doc = r.json()
    assert "cogging" in doc["informed"]["feed_forward"]
    assert doc["informed"]["feed_forward"]["cogging"]["per_rev"] == 8
    httpx.patch(f"{base}/api/params", json={"speed": "max"}).raise_for_status()
    deadline = time.monotonic() + 60
    while (st := httpx.get(f"{base}/api/state").json())["cycles"] < 3:
        assert time.monotonic() < deadline, "no tracking cycles with nfl_informed"
        time.sleep(0.2)
    assert st["mode"] == "track" and st["controller"] == "nfl_informed" and st["trip"] is None, st["trip"]
    assert st["informed"]["feed_forward"] == list(doc["informed"]["feed_forward"])
    assert st["informed"]["along_reference"] is True  # the paper's reference is periodic
    assert 0.0 < st["mean_cycle_rms_rps"] < 2.0, st["cycle_rms_history_rps"]
    # the gains it tracks with are the NFL's
    kv = httpx.get(f"{base}/api/params").json()["gains"]["nfl"]["kv"]
    httpx.patch(f"{base}/api/params", json={"gains": {"nfl": {"kv": kv * 1.1}}}).raise_for_status()
    assert httpx.get(f"{base}/api/state").json()["controller"] == "nfl_informed"


def test_the_queue_is_bounded_and_jobs_cancel(srv):
    base = srv
    ids = []
    for _ in range(5):  # one runs, four wait
        r = httpx.post(f"{base}/api/diagnoses", json={"recording": "cogging.csv"})
        assert r.status_code == 202, r.text
        ids.append(r.json()["id"])
    r = httpx.post(f"{base}/api/diagnoses", json={"recording": "cogging.csv"})
    assert r.status_code == 429 and "waiting" in r.json()["detail"]
    for i in reversed(ids):
        assert httpx.delete(f"{base}/api/diagnoses/{i}").status_code == 200
    deadline = time.monotonic() + 60
    while any(httpx.get(f"{base}/api/diagnoses/{i}").json()["state"] != "cancelled" for i in ids):
        assert time.monotonic() < deadline, "the jobs were not cancelled"
        time.sleep(0.3)
    assert httpx.get(f"{base}/api/diagnoses/999").status_code == 404
    assert httpx.delete(f"{base}/api/diagnoses/999").status_code == 404
    assert httpx.post(f"{base}/api/diagnoses", json={"recording": "../etc/passwd"}).status_code == 400
    assert httpx.post(f"{base}/api/diagnoses", json={"recording": "nothing.csv"}).status_code == 404
    assert httpx.post(f"{base}/api/diagnoses", json={"recording": 3}).status_code == 422


@pytest.mark.slow
def test_uploads_are_kept_checked_or_refused_whole(srv, cogging_csv, tmp_path):
    from urllib.parse import urlsplit

    from stribeck.server.app import UPLOAD_BODY_BYTES

    base = srv
    data = cogging_csv.read_bytes()
    r = httpx.post(f"{base}/api/recordings", files={"file": ("run 1.csv", data, "text/csv")})
    assert r.status_code == 201, r.text
    assert r.json()["name"] == "run1.csv"
    assert httpx.post(f"{base}/api/diagnoses", json={"recording": "run1.csv"}).status_code == 202
    # or the recording itself, uploaded to the job: kept in the folder under a safe name
    r = httpx.post(f"{base}/api/diagnoses", files={"file": ("probe (2).csv", data, "text/csv")})
    assert r.status_code == 202 and r.json()["recording"] == "probe2.csv", r.text
    for fmt in ("mf4", "mat"):  # the same recording as the other tools keep it
        r = httpx.post(f"{base}/api/recordings", files={"file": (f"run.{fmt}", _exported(cogging_csv, fmt), "x")})
        assert r.status_code == 201 and r.json()["name"] == f"run.{fmt}", r.text
    folder = tmp_path / "recordings"
    before = sorted(p.name for p in folder.iterdir())
    for name, body in (
        ("foreign.mcap", b"\x89PNG\r\n\x1a\n not a recording"),
        ("foreign.mf4", b"\x89PNG\r\n\x1a\n not a recording"),
        ("foreign.mat", b"MATLAB 5.0 MAT-file, cut"),
        ("cut.csv", data[: len(data) // 3].rsplit(b",", 1)[0]),
        ("notes.txt", b"t,u\n"),
        ("empty.csv", b""),
    ):
        for path in ("/api/recordings", "/api/diagnoses"):
            r = httpx.post(f"{base}{path}", files={"file": (name, body, "application/octet-stream")})
            assert r.status_code == 422 and r.json()["detail"], (path, name, r.text)
    assert sorted(p.name for p in folder.iterdir()) == before, "a refused upload left something behind"

    # over the limit: 413 before the body has all arrived, announced or streamed
    host, port = urlsplit(base).hostname, urlsplit(base).port
    for header in (f"Content-Length: {UPLOAD_BODY_BYTES + 1}", "Transfer-Encoding: chunked"):
        assert _answer_to_big_upload(host, port, header, UPLOAD_BODY_BYTES).startswith(b"HTTP/1.1 413"), header
    assert sorted(p.name for p in folder.iterdir()) == before


def _exported(csv: Path, fmt: str) -> bytes:
    """The interchange CSV ``csv`` as an MF4 or MAT file, by way of an MCAP recording."""
    from stribeck.core.recording.csv_io import read_csv
    from stribeck.core.recording.export import export_bytes
    from stribeck.core.recording.record import write_recording

    mcap = write_recording(read_csv(csv), csv.with_name(f"{csv.stem}-{fmt}.mcap"))
    return export_bytes(mcap, fmt)


def _answer_to_big_upload(host: str, port: int, header: str, limit: int) -> bytes:
    """What the server answers to an upload over ``limit`` bytes: announced (only the headers
    are sent) or streamed (chunks until just past the limit, then nothing more). The client
    never sends beyond what the server reads, so its close is a FIN, not a reset that would
    drop the answer on its way (a loaded host answers late)."""
    with socket.create_connection((host, port), timeout=60) as s:
        s.sendall(
            f"POST /api/recordings HTTP/1.1\r\nHost: {host}\r\n{header}\r\n"
            "Content-Type: multipart/form-data; boundary=x\r\n\r\n".encode()
        )
        if "chunked" in header:
            part = b'--x\r\nContent-Disposition: form-data; name="file"; filename="big.csv"\r\n\r\n'
            s.sendall(f"{len(part):x}\r\n".encode() + part + b"\r\n")
            chunk = b"a" * (1 << 20)
            for _ in range(limit // len(chunk) + 1):  # the last one crosses the limit
                s.sendall(b"100000\r\n" + chunk + b"\r\n")
        answer = b""
        with contextlib.suppress(TimeoutError, ConnectionResetError):
            while b"\r\n\r\n" not in answer and (more := s.recv(65536)):
                answer += more
        return answer


@pytest.mark.slow
def test_a_killed_worker_fails_its_job_with_a_reason_and_the_next_job_runs(srv):
    import os
    import signal

    base = srv
    j1 = httpx.post(f"{base}/api/diagnoses", json={"recording": "cogging.csv"}).json()
    deadline = time.monotonic() + 60
    while (j := httpx.get(f"{base}/api/diagnoses/{j1['id']}").json())["worker_pid"] is None:
        assert time.monotonic() < deadline, "the job never started its worker"
        time.sleep(0.05)
    os.kill(j["worker_pid"], signal.SIGKILL)
    while (j := httpx.get(f"{base}/api/diagnoses/{j1['id']}").json())["state"] in ("queued", "running"):
        assert time.monotonic() < deadline, "the killed job never ended"
        time.sleep(0.1)
    assert j["state"] == "failed" and "was killed (signal 9)" in j["error"], j
    j2 = httpx.post(f"{base}/api/diagnoses", json={"recording": "cogging.csv"}).json()
    deadline = time.monotonic() + 240
    while (j := httpx.get(f"{base}/api/diagnoses/{j2['id']}").json())["state"] in ("queued", "running"):
        assert time.monotonic() < deadline, "the next job did not finish"
        time.sleep(0.3)
    assert j["state"] == "done" and j["result"]["top_effect"] == "cogging", j


def test_a_finished_job_keeps_only_what_the_panel_draws():
    """plot_series: a few thousand points a curve, standstill left out of the residual as in
    the metric, instead of megabytes of signals held per job in the server's heap."""
    from dataclasses import replace

    import numpy as np

    from stribeck.core.diagnosis.result import Series
    from stribeck.server.messages import PlotSeries
    from stribeck.server.services.diagnosis_worker import PLOT_POINTS, plot_series

    n = 71_133
    rng = np.random.default_rng(0)
    t = np.arange(n) * 1e-3
    signals = {k: rng.normal(size=n) for k in ("u", "u_nominal", "u_after", "omega", "omega_sim_before")}
    signals |= {"t": t, "moving": rng.random(n) > 0.1, "omega_sim_after": rng.normal(size=n - 5)}
    series = Series(theta=None, x=None, fit=np.zeros(n, dtype=bool), **signals)
    got = plot_series(series)
    tr, before, after = got.residual
    assert len(tr) <= PLOT_POINTS + 1 and len(tr) > PLOT_POINTS // 2
    idx = np.searchsorted(t, tr)
    assert np.all(series.moving[idx])
    np.testing.assert_array_equal(before, series.u[idx] - series.u_nominal[idx])
    np.testing.assert_array_equal(after, series.u[idx] - series.u_after[idx])
    tl, omega, sim_before, sim_after = got.loop
    assert len(sim_before) == len(tl)
    assert len(tl) == len(omega) == len(sim_after) <= PLOT_POINTS + 1 and tl[-1] <= t[n - 6]
    assert sum(a.nbytes for part in (got.residual, got.loop) for a in part) < 300_000
    assert plot_series(replace(series, omega_sim_before=None, omega_sim_after=None)).loop is None
    assert plot_series(None) == PlotSeries(None, None)
