"""The loop thread's modes and trips, through the real API; and the validator alone."""

import contextlib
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
from hypothesis import given
from hypothesis import strategies as st
from pydantic import ValidationError
from serverutil import port_free, running_server, wait_state

from stribeck.core.errors import ParameterError
from stribeck.server.commands import WsMessage
from stribeck.server.hub import Hub
from stribeck.server.live import LiveSettings, apply_patch

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def fast(tmp_path):
    with running_server(tmp_path, speed="max") as (base, _):
        yield base


def test_identify_train_apply_track_through_the_api(fast):
    base = fast
    assert httpx.post(f"{base}/api/mode", json={"mode": "identify"}).status_code == 200
    st_ = wait_state(base, lambda s: s["mode"] == "identify")
    assert 0 <= st_["identification"]["progress"] < 1
    st_ = wait_state(base, lambda s: s["mode"] == "idle", timeout_s=120)
    assert st_["trip"] is None and st_["identification"]["pairs"] == 136
    ident = httpx.get(f"{base}/api/identification").json()
    assert ident["pairs"] == 136 and ident["max_abs_x_m"] < 0.15
    assert httpx.post(f"{base}/api/mode", json={"mode": "train"}).status_code == 200
    st_ = wait_state(base, lambda s: s["training"]["state"] == "done", timeout_s=60)
    assert st_["training"]["epochs"] <= 236
    assert len(httpx.get(f"{base}/api/training").json()["sse_per_epoch"]) > 1
    assert httpx.post(f"{base}/api/training/apply").status_code == 200
    w = httpx.get(f"{base}/api/params").json()["network"]
    assert w["W1"] == st_["training"]["W1"]
    r = httpx.post(f"{base}/api/mode", json={"mode": "track", "controller": "nfl", "reference": {"kind": "paper"}})
    assert r.status_code == 200
    st_ = wait_state(base, lambda s: s["cycles"] >= 3, timeout_s=60)
    assert st_["mean_cycle_rms_rps"] < 1.0  # NFL with the trained network, sim gains
    assert st_["cycle_rms_rps"] > 0
    assert httpx.post(f"{base}/api/stop").status_code == 200
    st_ = wait_state(base, lambda s: s["mode"] == "idle")
    assert st_["signals"]["u"] == 0.0


def test_home_returns_the_carriage(fast):
    base = fast
    httpx.patch(f"{base}/api/params", json={"reference": {"kind": "constant", "value_rps": 3.0}})
    httpx.post(f"{base}/api/mode", json={"mode": "track", "controller": "pid"})
    wait_state(base, lambda s: s["signals"]["x"] > 0.03)
    assert httpx.post(f"{base}/api/home").status_code == 200
    st_ = wait_state(base, lambda s: any(e["kind"] == "homed" for e in s["events"]), timeout_s=60)
    assert abs(st_["signals"]["x"]) < 0.001 and st_["activity"] is None and st_["mode"] == "idle"


TRIPS = [
    ("overspeed", {"limits": {"overspeed_rps": 5.0}}, {"mode": "track", "controller": "nfl"}),
    (
        "following_error",
        {"limits": {"following_error_rps": 0.5, "following_error_s": 0.1}},
        {"mode": "track", "controller": "pid"},
    ),
    ("saturation", {"gains": {"pid": {"kp": 5.0}}}, {"mode": "track", "controller": "pid"}),  # unstable gains
    ("travel_limit", {"reference": {"kind": "constant", "value_rps": 10.0}}, {"mode": "track", "controller": "nfl"}),
]


@pytest.mark.parametrize(("reason", "patch", "mode"), TRIPS, ids=[t[0] for t in TRIPS])
def test_each_trip_is_a_safe_stop_and_the_server_keeps_serving(fast, reason, patch, mode):
    base = fast
    assert httpx.patch(f"{base}/api/params", json=patch).status_code == 200
    assert httpx.post(f"{base}/api/mode", json=mode).status_code == 200
    st_ = wait_state(base, lambda s: s["trip"] is not None, timeout_s=60)
    assert st_["trip"]["reason"] == reason, st_["trip"]
    assert st_["mode"] == "idle" and st_["signals"]["u"] == 0.0
    assert any(e["kind"] == "trip" and e["reason"] == reason for e in st_["events"])
    t = st_["sim_time_s"]
    wait_state(base, lambda s: s["sim_time_s"] > t + 1.0)  # the loop lives on
    assert httpx.post(f"{base}/api/mode", json={"mode": "idle"}).status_code == 200
    assert httpx.get(f"{base}/api/state").json()["trip"] is None


def test_non_finite_state_trips_and_recovers(tmp_path):
    from serverutil import app_of

    with running_server(tmp_path, speed="max", loop="thread") as (base, server):
        httpx.post(f"{base}/api/mode", json={"mode": "track", "controller": "nfl"})
        lt = app_of(server).state.loop

        # what a numerical blow-up would leave (test only: reaches into the loop; a write in the
        # middle of a block is overwritten by that block's end, so poke until it is seen)
        def poked(s):
            if s["trip"] is None:
                lt.loop.x[1] = np.nan
            return s["trip"] is not None

        st_ = wait_state(base, poked)
        assert st_["trip"]["reason"] == "non_finite"
        t = st_["sim_time_s"]
        st_ = wait_state(base, lambda s: s["sim_time_s"] > t + 1.0)
        assert np.isfinite(st_["signals"]["omega"])


json_values = st.recursive(
    st.none() | st.booleans() | st.floats() | st.integers() | st.text(max_size=20),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=12), inner, max_size=5),
    max_leaves=30,
)
ops = st.sampled_from(["params", "mode", "stop", "home", "apply_training", "load_paramset", "x"])
keys = st.sampled_from(["controller", "gains", "network", "reference", "speed", "limits", "u_ref_A", "mode", "pid"])


@given(
    body=st.fixed_dictionaries({"op": ops}, optional={"gains": json_values, "mode": json_values}).flatmap(
        lambda d: st.dictionaries(keys, json_values, max_size=3).map(lambda extra: {**extra, **d})
    ),
    ident=st.one_of(st.integers(), st.text(max_size=5), st.none(), st.floats()),
)
def test_validator_never_crashes_and_valid_patches_always_apply(body, ident):
    doc = {"type": "command", "id": ident, "body": body}
    try:
        msg = WsMessage.model_validate_json(json.dumps(doc))
    except ValidationError:
        return
    except ValueError as exc:  # json.dumps of NaN gives 'NaN', which the JSON parser must refuse cleanly
        pytest.fail(f"not a ValidationError: {exc!r}")
    if msg.body.op == "params":
        with contextlib.suppress(ParameterError):
            apply_patch(LiveSettings(), msg.body)


def test_sigterm_shuts_down_and_frees_the_ports(tmp_path):
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    p = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "stribeck.cli",
            "serve",
            "--no-panel",
            "--no-foxglove",
            "--port",
            str(port),
            "--paramsets",
            str(tmp_path),
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ),
    )
    try:
        line = p.stdout.readline()
        assert f"127.0.0.1:{port}" in line
        wait_state(f"http://127.0.0.1:{port}", lambda s: s["sim_time_s"] > 0.2, timeout_s=60)
        p.send_signal(signal.SIGTERM)
        # uvicorn shuts down cleanly, then re-raises the signal for the default handler
        assert p.wait(30) in (0, -signal.SIGTERM)
        assert "Traceback" not in p.stderr.read()
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(10)
        p.stdout.close()
        p.stderr.close()
    deadline = time.monotonic() + 10
    while not port_free(port):
        assert time.monotonic() < deadline, "port still taken"
        time.sleep(0.1)


@pytest.mark.slow
def test_identification_gives_the_same_pairs_at_x10_and_max(tmp_path):
    """The speed only paces the same fixed-step simulation (and sets its block length): what
    the panel promises beside its speed buttons."""
    pairs = {}
    for speed in ("max", "10"):
        with running_server(tmp_path / speed) as (base, _):
            assert httpx.patch(f"{base}/api/params", json={"speed": speed}).status_code == 200
            assert httpx.post(f"{base}/api/mode", json={"mode": "identify"}).status_code == 200
            wait_state(base, lambda s: s["mode"] == "idle" and (s["identification"] or {}).get("pairs"), timeout_s=120)
            pairs[speed] = httpx.get(f"{base}/api/identification").json()
    assert pairs["max"]["omega_rps"] == pairs["10"]["omega_rps"]
    assert pairs["max"]["current_A"] == pairs["10"]["current_A"]
    assert len(pairs["max"]["omega_rps"]) == 136


def test_a_block_kept_from_the_interpreter_lock_says_so(tmp_path):
    """A thread of the loop's process that holds the interpreter lock in one long C call (here
    ``sum`` over a range, which never lets go of it) keeps the loop from running: the block is
    a ``late_block`` event whose time is neither computing nor waiting for a CPU."""
    with running_server(tmp_path, loop="thread") as (base, _):
        httpx.post(f"{base}/api/mode", json={"mode": "track", "controller": "nfl"}).raise_for_status()
        time.sleep(0.5)
        held = []
        for _ in range(10):  # each hold some 20-100 ms: late, but short of a stall (0.25 s)
            t0 = time.perf_counter()
            sum(range(3_000_000))
            held.append((time.perf_counter() - t0) * 1e3)
            time.sleep(0.1)
        late = wait_state(base, lambda s: [e for e in s["events"] if e["kind"] == "late_block"])
    late = [e for e in late["events"] if e["kind"] == "late_block"]
    worst = max(late, key=lambda e: e["other_ms"])
    assert worst["other_ms"] > 10 and worst["other_ms"] > 0.5 * worst["late_ms"], (worst, held)
    assert worst["cpu_ms"] < 0.5 * worst["other_ms"], (worst, held)
    # asleep twice: its pacing wait, then the wait for the lock (a stolen CPU leaves one)
    assert worst["sleeps"] >= 2 and worst["steal_ms"] >= 0.0, (worst, held)


def test_lateness_tells_blocks_near_a_steal_from_the_others():
    """Blocks late because the hypervisor took the machine's CPUs (a steal seen in the block, or
    the blocks after it that catch up) are counted apart; a late block far from any is not."""
    hub = Hub()
    late = [0.0001] * 100
    late[40:44] = [0.035, 0.031, 0.026, 0.021]  # a steal of 35 ms at block 40, and the catching up
    late[80] = 0.012  # late with no steal near
    steal = [0.0] * 100
    steal[41] = 0.03  # counted at the next tick
    hub.record_lateness(late, steal)
    lat = hub.lateness(100)
    assert lat["max_ms"] == pytest.approx(35.0) and lat["over_10_ms"] == 5
    assert lat["steal_ms"] == pytest.approx(30.0)
    assert lat["max_ms_without_steal"] == pytest.approx(12.0) and lat["over_10_ms_without_steal"] == 1
    assert lat["blocks_near_steal"] == 13


def test_a_long_catch_up_after_a_steal_counts_as_near_it():
    """After 100 ms taken the loop catches up over some 20 blocks, each late by what is left: all
    of them count as near the steal (a fixed window of 10 blocks called the tail of the run
    "47 ms late away from steal"); a late block that starts a run of its own does not."""
    hub = Hub()
    late = [0.0001] * 100
    late[30:52] = [0.098 - 0.0045 * i for i in range(22)]  # then 0.1 ms from block 52 on
    late[70] = 0.015
    steal = [0.0] * 100
    steal[31] = 0.1
    hub.record_lateness(late, steal)
    lat = hub.lateness(100)
    assert lat["max_ms_without_steal"] == pytest.approx(15.0) and lat["over_10_ms_without_steal"] == 1
    assert lat["blocks_near_steal"] == 53 - 29  # two before the steal to the end of its catch-up


def test_a_reader_far_behind_gets_the_newest_blocks_and_a_count_of_the_rest():
    """Hub.since with ``newest``: the blocks a reader fell behind by are counted as lost, not
    handed out (its work per frame stays bounded), and none is given twice."""
    from stribeck.core.trace import Trace

    hub = Hub(max_blocks=100)
    for k in range(150):
        hub.publish(Trace({"t": np.array([k * 0.005])}), {})
    blocks, lost = hub.since(0)
    assert [s for s, _ in blocks] == list(range(51, 151)) and lost == 50  # the ring kept 100
    blocks, lost = hub.since(0, newest=10)
    assert [s for s, _ in blocks] == list(range(141, 151)) and lost == 140
    blocks, lost = hub.since(145, newest=10)
    assert [s for s, _ in blocks] == list(range(146, 151)) and lost == 0
    assert hub.since(150, newest=10) == ([], 0)
