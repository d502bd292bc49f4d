"""The API against a real uvicorn on a free loopback port."""

import base64
import json
import math
import os
import socket
import threading
import time
from dataclasses import replace

import httpx
import numpy as np
import pytest
from serverutil import app_of, running_server, wait_state
from websockets.sync.client import connect

from stribeck.bench.subprocess_server import serve_process
from stribeck.core.control import PIDGains
from stribeck.core.loop import ClosedLoop, LoopConfig
from stribeck.core.params import GAIN_SETS
from stribeck.core.reference import Constant
from stribeck.core.trace import Trace


@pytest.fixture
def srv(tmp_path):
    with running_server(tmp_path) as (base, server):
        yield base, server


def headless_from(k0: int, cfg: LoopConfig) -> ClosedLoop:
    """The loop the server ran, re-simulated headless from rest at step ``k0`` under ``cfg``
    (its reference starting there, as a mode command starts it)."""
    loop = ClosedLoop(LoopConfig(controller="open_loop", reference=Constant(0.0)))
    loop.k = k0
    loop.configure(cfg, reset_controller=True)
    loop.restart_reference()
    return loop


def ws_url(base, query=""):
    return base.replace("http", "ws") + "/ws" + query


def frames(ws, n=None, until=None, timeout_s=10.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        m = json.loads(ws.recv(timeout=timeout_s))
        if m["type"] != "frame":
            continue
        if until is None or until(m):
            return m
    raise AssertionError("no matching frame")


def replies(ws, n, timeout_s=10.0):
    out = []
    while len(out) < n:
        m = json.loads(ws.recv(timeout=timeout_s))
        if m["type"] != "frame":
            out.append(m)
    return out


def test_state_has_the_documented_fields(srv):
    base, _ = srv
    st = httpx.get(f"{base}/api/state").json()
    for k in (
        "mode",
        "sim_time_s",
        "controller",
        "realtime_factor",
        "lateness_p99_ms",
        "signals",
        "cycle_rms_rps",
        "mean_cycle_rms_rps",
        "cycles",
        "trip",
        "error",
    ):
        assert k in st, k
    assert set(st["signals"]) >= {"t", "u", "omega", "omega_ref", "theta", "x", "friction_hat", "error"}
    time.sleep(0.3)
    assert httpx.get(f"{base}/api/state").json()["sim_time_s"] > st["sim_time_s"]
    doc = httpx.get(f"{base}/openapi.json").json()
    kp = doc["components"]["schemas"]["PIDGainsPatch"]["properties"]["kp"]
    assert "[A/rps]" in kp["description"]  # units and ranges are documented


def test_patch_shows_in_next_frame_and_state_with_its_time(srv):
    base, _ = srv
    with connect(ws_url(base)) as ws:
        frames(ws)
        r = httpx.patch(f"{base}/api/params", json={"gains": {"pid": {"kp": 0.0234}}})
        assert r.status_code == 200, r.text
        t_applied = r.json()["applied_at_s"]
        f = frames(ws, until=lambda m: m["state"]["params"]["gains"]["pid"]["kp"] == 0.0234, timeout_s=2)
        assert f["state"]["sim_time_s"] >= t_applied
    st = httpx.get(f"{base}/api/state").json()
    assert st["params"]["gains"]["pid"]["kp"] == 0.0234
    ev = [e for e in st["events"] if e["kind"] == "params"][-1]
    assert ev["t_s"] == pytest.approx(t_applied) and ev["changed"] == {"gains": {"pid": {"kp": 0.0234}}}


def test_command_during_track_changes_the_trajectory_from_that_block(srv):
    base, server = srv
    hub = app_of(server).state.hub
    r0 = httpx.post(f"{base}/api/mode", json={"mode": "track", "controller": "pid"}).json()
    time.sleep(0.4)
    r1 = httpx.patch(f"{base}/api/params", json={"gains": {"pid": {"kp": 0.05}}}).json()
    time.sleep(0.4)
    blocks, _ = hub.since(0)
    rec = Trace.concat([tr for _, tr in blocks])
    dt = 1e-4
    k0, k1 = round(r0["applied_at_s"] / dt), round(r1["applied_at_s"] / dt)
    sel = (np.round(rec["t"] / dt) >= k0) & (np.round(rec["t"] / dt) < k1 + 2000)
    got = {k: v[sel] for k, v in rec.signals.items()}
    # re-simulate headless: the same loop from rest at k0, the gain changed at k1
    cfg = LoopConfig(controller="pid", gains=GAIN_SETS["sim"]["pid"])
    loop = headless_from(k0, cfg)
    a = loop.run(k1 - k0)
    loop.configure(replace(cfg, gains=PIDGains(kp=0.05, ki=0.07, kd=0.005)))
    b = loop.run(2000)
    want = np.concatenate([a["omega"], b["omega"]])
    assert np.array_equal(got["omega"], want)
    # and the change mattered: the old gain would have given another trajectory
    loop2 = headless_from(k0, cfg)
    assert not np.array_equal(loop2.run(k1 - k0 + 2000)["omega"], want)


def test_rig_switches_live_between_nominal_and_a_stand_in(srv):
    from stribeck.core.standin import Standin, make_effect

    base, server = srv
    hub = app_of(server).state.hub
    r0 = httpx.post(f"{base}/api/mode", json={"mode": "track", "controller": "nfl"}).json()
    time.sleep(0.3)
    rig = {"fidelity": "standin", "effects": {"cogging": {"amplitude_A": 0.03, "per_rev": 8}, "backlash": {}}}
    r1 = httpx.patch(f"{base}/api/params", json={"rig": rig})
    assert r1.status_code == 200, r1.text
    time.sleep(0.3)
    r2 = httpx.patch(f"{base}/api/params", json={"rig": {"fidelity": "nominal"}}).json()
    time.sleep(0.3)
    st = httpx.get(f"{base}/api/state").json()
    assert st["params"]["rig"] == {"fidelity": "nominal"} and st["mode"] == "track" and st["trip"] is None
    assert any(e["kind"] == "rig" for e in st["events"])
    blocks, _ = hub.since(0)
    rec = Trace.concat([tr for _, tr in blocks])
    dt = 1e-4
    k0, k1, k2 = (round(r["applied_at_s"] / dt) for r in (r0, r1.json(), r2))
    sel = (np.round(rec["t"] / dt) >= k0) & (np.round(rec["t"] / dt) < k2 + 1000)
    # re-simulate headless: nominal, then the stand-in from k1, then nominal again from k2
    cfg = LoopConfig(controller="nfl", gains=GAIN_SETS["sim"]["nfl"])
    loop = headless_from(k0, cfg)
    a = loop.run(k1 - k0)
    sd = Standin.unit((make_effect("cogging", amplitude_A=0.03, per_rev=8), make_effect("backlash")), spread=None)
    loop.configure(replace(cfg, standin=sd))
    b = loop.run(k2 - k1)
    loop.configure(cfg)
    c = loop.run(1000)
    want = np.concatenate([a["omega"], b["omega"], c["omega"]])
    assert np.array_equal(rec["omega"][sel], want)
    # and the switch mattered: the nominal rig throughout gives another trajectory
    nominal = headless_from(k0, cfg)
    assert not np.array_equal(nominal.run(len(want))["omega"], want)


BAD_REST = [
    ("PATCH", "/api/params", b"{not json"),
    ("PATCH", "/api/params", json.dumps({"gains": {"pid": {"kp": "fast"}}})),
    ("PATCH", "/api/params", b'{"gains": {"pid": {"kp": NaN}}}'),
    ("PATCH", "/api/params", b'{"gains": {"pid": {"kp": Infinity}}}'),
    ("PATCH", "/api/params", b'{"gains": {"pid": {"kp": -Infinity}}}'),
    ("PATCH", "/api/params", json.dumps({"gains": {"pid": {"kp": 1e300}}})),
    ("PATCH", "/api/params", json.dumps({"gains": {"pid": {"kp": True}}})),
    ("PATCH", "/api/params", json.dumps({"gains": {"pid": {"kp": 0.02, "zeta": 1}}})),
    ("PATCH", "/api/params", json.dumps({"gain": {"pid": {"kp": 0.02}}})),
    ("PATCH", "/api/params", json.dumps({"network": {"W2": [1, 2]}})),
    ("PATCH", "/api/params", json.dumps({"network": {"mask": [[2, 0], [1, 0], [0, 1]]}})),
    ("PATCH", "/api/params", json.dumps({"reference": {"kind": "square"}})),
    ("PATCH", "/api/params", json.dumps({"speed": "100"})),
    ("PATCH", "/api/params", json.dumps({"gains": {"pid": {"kp": 0.03}}, "limits": {"overspeed_rps": -1}})),
    ("PATCH", "/api/params", b"[]"),
    ("PATCH", "/api/params", json.dumps({"rig": {"fidelity": "lab"}})),
    ("PATCH", "/api/params", json.dumps({"rig": {"fidelity": "standin", "scenario": "no-such"}})),
    ("PATCH", "/api/params", json.dumps({"rig": {"fidelity": "standin", "scenario": "../../etc"}})),
    ("PATCH", "/api/params", json.dumps({"rig": {"fidelity": "standin", "effects": {"gremlins": {}}}})),
    ("PATCH", "/api/params", json.dumps({"rig": {"fidelity": "standin", "effects": {"cogging": {"per_rev": 2.5}}}})),
    ("PATCH", "/api/params", b'{"rig": {"fidelity": "standin", "effects": {"backlash": {"gap_rev": NaN}}}}'),
    ("PATCH", "/api/params", json.dumps({"rig": {"fidelity": "nominal", "scenario": "lab-rig"}})),
    ("PATCH", "/api/params", b"x" * (1024 * 1024)),
    ("POST", "/api/mode", json.dumps({"mode": "dance"})),
    ("POST", "/api/mode", json.dumps({"mode": "train"})),  # no identification yet: 409
    ("GET", "/api/paramsets/..%2F..%2Fetc%2Fpasswd", None),
    ("PUT", "/api/paramsets/bad name", None),
    ("PUT", "/api/paramsets/paper-sim", None),
    ("POST", "/api/paramsets/nosuch/load", None),
]


def test_bad_rest_inputs_get_errors_and_change_nothing(srv):
    base, _ = srv
    before = httpx.get(f"{base}/api/state").json()
    for method, path, body in BAD_REST:
        r = httpx.request(method, base + path, content=body, headers={"content-type": "application/json"})
        assert 400 <= r.status_code < 500, (method, path, body if body is None else body[:60], r.status_code, r.text)
        assert r.json()["detail"]
    after = httpx.get(f"{base}/api/state").json()
    assert after["params"] == before["params"] and after["mode"] == "idle"
    assert after["sim_time_s"] > before["sim_time_s"]  # the loop kept going
    assert after["commands_applied"] == before["commands_applied"]


def test_bad_websocket_messages_get_errors_and_the_connection_stays(srv):
    base, _ = srv
    before = httpx.get(f"{base}/api/state").json()
    bad = [
        "{not json",
        "[]",
        json.dumps({"type": "command", "id": 1}),
        json.dumps({"type": "command", "id": 2, "body": {"op": "params", "gains": {"pid": {"kp": "x"}}}}),
        '{"type": "command", "id": 3, "body": {"op": "params", "gains": {"pid": {"kp": NaN}}}}',
        '{"type": "command", "id": 4, "body": {"op": "params", "gains": {"pid": {"kp": Infinity}}}}',
        json.dumps({"type": "command", "id": 5, "body": {"op": "params", "gains": {"pid": {"kp": 1e308}}}}),
        json.dumps({"type": "command", "id": 6, "body": {"op": "params", "extra": 1}}),
        json.dumps({"type": "command", "id": 7, "body": {"op": "launch"}}),
        json.dumps({"type": "hello", "id": 8, "body": {"op": "stop"}}),
        json.dumps({"type": "command", "id": 9, "body": {"op": "mode", "mode": "train"}}),
        "x" * (1024 * 1024),
    ]
    with connect(ws_url(base), max_size=None) as ws:
        for msg in bad:
            ws.send(msg)
        ws.send(b"\x00\x01binary")
        got = replies(ws, len(bad) + 1)
        assert all(m["type"] == "error" and m["detail"] for m in got), got
        ids = [m["id"] for m in got]
        assert 9 in ids and 2 in ids
        ws.send(json.dumps({"type": "command", "id": "ok", "body": {"op": "stop"}}))
        (ack,) = replies(ws, 1)
        assert ack == {"type": "ack", "id": "ok", "applied_at_s": ack["applied_at_s"]}
    after = httpx.get(f"{base}/api/state").json()
    assert after["params"] == before["params"] and after["sim_time_s"] > before["sim_time_s"]


def test_token_guards_commands_not_watching(tmp_path):
    with running_server(tmp_path, token="s3cret") as (base, _):
        assert httpx.patch(f"{base}/api/params", json={"gains": {"pid": {"kp": 0.02}}}).status_code == 401
        h = {"Authorization": "Bearer wrong"}
        assert httpx.post(f"{base}/api/stop", headers=h).status_code == 401
        assert httpx.get(f"{base}/api/state").status_code == 200
        h = {"Authorization": "Bearer s3cret"}
        assert httpx.patch(f"{base}/api/params", json={"gains": {"pid": {"kp": 0.02}}}, headers=h).status_code == 200
        cmd = json.dumps({"type": "command", "id": 1, "body": {"op": "stop"}})
        with connect(ws_url(base)) as ws:
            frames(ws)  # an observer still sees frames
            ws.send(cmd)
            assert replies(ws, 1)[0]["type"] == "error"
        with connect(ws_url(base, "?token=s3cret")) as ws:
            ws.send(cmd)
            assert replies(ws, 1)[0]["type"] == "ack"


def test_foreign_origin_refused(srv):
    base, _ = srv
    with pytest.raises(Exception), connect(ws_url(base), origin="http://evil.example"):  # noqa: B017
        pass
    with connect(ws_url(base), origin="http://127.0.0.1:8080") as ws:
        frames(ws)


def test_parameter_sets_save_load_diff(srv):
    base, _ = srv
    names = [s["name"] for s in httpx.get(f"{base}/api/paramsets").json()]
    assert {"paper-sim", "paper-exp"} <= set(names)
    assert httpx.put(f"{base}/api/paramsets/mine").status_code == 200
    r = httpx.post(f"{base}/api/paramsets/paper-exp/load")
    assert r.status_code == 200, r.text
    st = httpx.get(f"{base}/api/state").json()
    assert st["params"]["gains"]["pid"] == {"kp": 0.005, "ki": 0.04, "kd": 0.001, "n": 100.0}
    d = httpx.get(f"{base}/api/paramsets/mine/diff").json()
    assert {x["field"] for x in d} >= {"gains.pid.kp", "gains.nfl.kp", "gains.nfl.kv"}
    assert httpx.post(f"{base}/api/paramsets/mine/load").status_code == 200
    assert httpx.get(f"{base}/api/paramsets/mine/diff").json() == []
    assert httpx.delete(f"{base}/api/paramsets/mine").status_code == 200
    assert httpx.get(f"{base}/api/paramsets/mine").status_code == 404


class RawSlowClient:
    """A websocket client on a bare socket that reads only when told to (a client library
    reads in the background); a tiny receive buffer, as on a slow link."""

    def __init__(self, base: str) -> None:
        host, port = base.split("//")[1].split(":")
        self.sock = socket.socket()
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 2048)
        self.sock.connect((host, int(port)))
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall(
            f"GET /ws HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
            f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n".encode()
        )
        head = b""
        while b"\r\n\r\n" not in head:
            head += self.sock.recv(1)
        assert b" 101 " in head.split(b"\r\n")[0]

    def _exact(self, n: int) -> bytes:
        buf = b""
        while len(buf) < n:
            chunk = self.sock.recv(n - len(buf))
            assert chunk, "server closed"
            buf += chunk
        return buf

    def message(self) -> dict | None:
        b0, b1 = self._exact(2)
        n = b1 & 0x7F
        if n == 126:
            n = int.from_bytes(self._exact(2), "big")
        elif n == 127:
            n = int.from_bytes(self._exact(8), "big")
        payload = self._exact(n)
        return json.loads(payload) if b0 & 0x0F == 1 else None


def test_slow_client_beside_ten_normal_ones(tmp_path):
    # the server in a process of its own, as `stribeck serve` runs: in this one it would share
    # the interpreter lock with the ten clients' threads, and a loaded host made them, not the
    # slow client, fall behind (6 gaps in 98 frames once, under two xdist workers)
    with serve_process(folder=tmp_path) as served:
        _slow_beside_normal(served.base)


def _slow_beside_normal(base: str) -> None:
    counts = [0] * 10
    stop = threading.Event()

    gaps = [0] * 10

    def normal(i):
        with connect(ws_url(base)) as ws:
            last = None
            while not stop.is_set():
                m = json.loads(ws.recv(timeout=5))
                if m["type"] == "frame":
                    counts[i] += 1
                    # each frame covers the blocks since the one before: no frame or block lost
                    if m["dropped_frames"] or m["lost_blocks"] or (last is not None and m["seq"] <= last):
                        gaps[i] += 1
                    last = m["seq"]

    threads = [threading.Thread(target=normal, args=(i,), daemon=True) for i in range(10)]
    slow = RawSlowClient(base)
    t0 = httpx.get(f"{base}/api/state").json()["sim_time_s"]
    for t in threads:
        t.start()
    time.sleep(4.0)  # the slow client reads nothing meanwhile
    t1 = httpx.get(f"{base}/api/state").json()["sim_time_s"]
    stop.set()
    for t in threads:
        t.join(10)
    told = None
    for _ in range(500):
        m = slow.message()
        if m and m["type"] == "frame" and m["dropped_frames"] > 0:
            told = m["dropped_frames"]
            break
    slow.sock.close()
    assert told is not None and told > 10  # it lost frames and was told how many
    assert t1 - t0 > 3.0  # the loop kept real time
    assert min(counts) > 40, counts  # the others kept about 30 frames/s for 4 s
    # and their frames have (almost) no gaps meanwhile: on a loaded machine a client thread of
    # this test may fall behind for a moment itself and be told so, a frame or two in 120
    assert all(g <= 0.05 * c for g, c in zip(gaps, counts, strict=True)), (gaps, counts)


def test_websocket_clients_are_bounded_with_1013(tmp_path):
    from websockets.exceptions import ConnectionClosed

    with running_server(tmp_path, max_clients=2) as (base, _):
        a, b = connect(ws_url(base)), connect(ws_url(base))
        for ws in (a, b):
            assert json.loads(ws.recv(timeout=10))["type"] == "frame"
        with connect(ws_url(base)) as c:
            with pytest.raises(ConnectionClosed) as closed:
                c.recv(timeout=10)
            assert closed.value.rcvd.code == 1013 and "2 clients already watch" in closed.value.rcvd.reason
        a.close()
        deadline = time.monotonic() + 10
        while len(httpx.get(f"{base}/api/state").json()["clients"]) >= 2:
            assert time.monotonic() < deadline, "the closed client was not let go"
            time.sleep(0.1)
        with connect(ws_url(base)) as d:  # a place is free again
            assert json.loads(d.recv(timeout=10))["type"] == "frame"
        b.close()


def test_websocket_frames_are_not_compressed(srv):
    """The server declines permessage-deflate, which a client offers by default: each
    connection's zlib state came and went in the server's heap with every client (the README's
    soak), and a frame goes to each client as it was serialised once."""
    base, _ = srv
    with connect(ws_url(base)) as ws:
        assert ws.request.headers.get("Sec-WebSocket-Extensions"), "the client offers deflate"
        assert ws.response.headers.get("Sec-WebSocket-Extensions") is None
        assert json.loads(ws.recv(timeout=10))["type"] == "frame"


def test_frames_envelope_keeps_peaks(srv):
    base, server = srv
    httpx.post(f"{base}/api/mode", json={"mode": "track", "controller": "nfl"})
    with connect(ws_url(base, "?rate=5&signals=u,omega")) as ws:
        f = frames(ws, until=lambda m: m["samples"] > 1000)
        assert set(f["signals"]) == {"u", "omega"}
        assert len(f["t"]) <= 240 < f["samples"]
        lo, hi = np.array(f["signals"]["u"]["min"]), np.array(f["signals"]["u"]["max"])
        assert np.all(lo <= hi)
    # envelope of the full-rate blocks agrees with their extremes
    blocks, _ = app_of(server).state.hub.since(0)
    u = np.concatenate([tr["u"] for _, tr in blocks])
    assert np.isfinite(u).all() and math.isfinite(float(hi.max()))


def test_frames_carry_the_live_state_and_the_newest_finished_captures(srv):
    """A frame's state leaves out what only grows while one watches (the per-cycle RMS history,
    all but the newest FRAME_CAPTURES finished captures); GET /api/state keeps them all."""
    from stribeck.server.frames import FRAME_CAPTURES

    base, _ = srv
    ids = []
    for _ in range(FRAME_CAPTURES + 2):
        r = httpx.post(f"{base}/api/captures", json={"signals": ["omega"], "length_s": 0.05})
        assert r.status_code == 200, r.text
        ids.append(r.json()["id"])
    st = wait_state(base, lambda s: sum(c["state"] == "done" for c in s["captures"]) == len(ids), timeout_s=60)
    assert "cycle_rms_history_rps" in st
    names = [c["recording"] for c in st["captures"]]
    assert len(set(names)) == len(ids), f"captures started in one second share a file: {names}"
    with connect(ws_url(base)) as ws:
        f = frames(ws)
    assert "cycle_rms_history_rps" not in f["state"]
    assert "_same" not in st and "_same" not in f["state"]  # the loop process's shorthand stays inside
    assert [c["id"] for c in f["state"]["captures"]] == ids[-FRAME_CAPTURES:]
    assert f["state"]["captures"][-1] == next(c for c in st["captures"] if c["id"] == ids[-1])
