"""Floods don't reach the loop: each client's commands are rate-bounded, a stop never is, and
the loop's command path refuses past its bound instead of queueing without end."""

from __future__ import annotations

import concurrent.futures as cf
import json
import os
import signal
import threading
import time

import httpx
import pytest
from serverutil import app_of, running_server
from websockets.sync.client import connect

from stribeck.server import commands as cm
from stribeck.server.ratebound import BURST_S, COMMAND_BURST, COMMANDS_PER_S, Bucket, RateBound


def test_a_bucket_lets_a_burst_through_then_the_rate():
    b = Bucket(tokens=COMMAND_BURST, t_s=0.0)
    assert all(b.take(0.0) == 0.0 for _ in range(int(COMMAND_BURST)))
    wait = b.take(0.0)
    assert wait == pytest.approx(1.0 / COMMANDS_PER_S)
    assert b.take(wait) == 0.0 and b.take(wait) > 0  # one token came back in that time
    assert sum(b.take(10.0) == 0.0 for _ in range(1000)) == int(COMMAND_BURST)  # never past the burst


def test_clients_have_buckets_of_their_own():
    rb = RateBound()
    for _ in range(int(COMMAND_BURST)):
        rb.wait_s("a")
    assert rb.wait_s("a") > 0 and rb.wait_s("b") == 0.0 and rb.refused == 1


RATE = 20.0
"""the bound of these servers [1/s]: below what one client reaches here (about 150 commands/s
over one websocket, each answered before the next is read)"""


def _kp(k: int) -> str:
    return json.dumps({"type": "command", "id": k, "body": {"op": "params", "gains": {"pid": {"kp": 1.0 + k * 1e-3}}}})


def _replies(ws, n: int) -> dict:
    out = {}
    while len(out) < n:
        m = json.loads(ws.recv(timeout=30))
        if m["type"] in ("ack", "error"):
            out[m["id"]] = m
    return out


def test_a_flooding_websocket_client_is_refused_with_retry_after_and_the_others_are_not(tmp_path):
    with running_server(tmp_path, commands_per_s=RATE) as (base, _):
        url = base.replace("http://", "ws://") + "/ws?rate=1"
        with connect(url) as flood, connect(url + "&token=calm") as calm:
            n, t0 = 200, time.monotonic()
            for k in range(n):
                flood.send(_kp(k))
            flood.send(json.dumps({"type": "command", "id": "stop", "body": {"op": "stop"}}))
            replies = _replies(flood, n + 1)
            elapsed_s = time.monotonic() - t0
            refused = [m for m in replies.values() if m["type"] == "error"]
            applied = n + 1 - len(refused) - 1  # the stop aside
            assert refused and applied <= RATE * BURST_S + RATE * elapsed_s + 1, (applied, elapsed_s)
            assert all("commands/s" in m["detail"] and m["retry_after_s"] > 0 for m in refused)
            assert replies["stop"]["type"] == "ack"  # a stop is never refused
            calm.send(_kp(1500))
            assert _replies(calm, 1)[1500]["type"] == "ack"  # another client: a bucket of its own
        assert httpx.get(f"{base}/api/state").json()["params"]["gains"]["pid"]["kp"] == 2.5


def test_a_flooding_http_client_gets_429_with_retry_after_and_its_stop_goes_through(tmp_path):
    with running_server(tmp_path, commands_per_s=RATE) as (base, _), httpx.Client(base_url=base) as c:
        with cf.ThreadPoolExecutor(16) as pool:  # one at a time, each waits for the loop's block
            answers = list(pool.map(lambda _: c.patch("/api/params", json={"gains": {"pid": {"kp": 1.0}}}), range(200)))
        late = [r for r in answers if r.status_code == 429]
        assert len(late) > 100 and {r.status_code for r in answers} == {200, 429}
        assert all(r.headers["Retry-After"] == "1" and "commands/s" in r.json()["detail"] for r in late)
        assert c.post("/api/stop").status_code == 200
        other = {"Authorization": "Bearer another"}  # a client of its own, though at the same address
        assert c.patch("/api/params", json={"gains": {"pid": {"kp": 1.0}}}, headers=other).status_code == 200


def test_a_stalled_loop_process_refuses_commands_past_its_bound_and_serves_them_after(tmp_path):
    with running_server(tmp_path) as (base, server):
        lt = app_of(server).state.loop
        os.kill(lt.process.pid, signal.SIGSTOP)
        try:
            patch = cm.ParamsPatch.model_validate({"gains": {"pid": {"kp": 1.5}}})
            done = threading.Event()
            futures: list[cf.Future] = []
            threading.Thread(target=lambda: (futures.extend(lt.submit(patch) for _ in range(400)), done.set())).start()
            assert done.wait(10), "submit blocked on a loop that reads nothing"
            stop = lt.submit(cm.StopOp(op="stop"))
            busy = [f for f in futures if f.done() and isinstance(f.exception(), cm.LoopBusyError)]
            assert len(busy) == 400 - cm.MAX_PENDING_COMMANDS and not stop.done()
            assert httpx.patch(f"{base}/api/params", json={"gains": {"pid": {"kp": 2.0}}}).status_code == 503
        finally:
            os.kill(lt.process.pid, signal.SIGCONT)
        waiting = [f for f in futures if f not in busy]
        assert all(f.result(30) for f in waiting) and stop.result(30)
        assert httpx.patch(f"{base}/api/params", json={"gains": {"pid": {"kp": 2.0}}}).status_code == 200
