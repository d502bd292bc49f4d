"""The live rig in a Foxglove client: npm's @foxglove/ws-protocol (an implementation of the
protocol that is not foxglove-sdk's) against a real server on loopback with a token. It watches
every channel, sets kv before and after it offers the token, sets one out of range, and calls
stop and a mode that does not exist (tests/foxglove_client/check.mjs)."""

import itertools
import json
import math
import shutil
import subprocess
from pathlib import Path

import httpx
import pytest
from serverutil import running_server

from stribeck.bench.subprocess_server import free_port
from stribeck.server.foxglove.channels import SIGNAL_STRIDES, event_messages, new_events, signal_rows
from stribeck.server.foxglove.params import flatten, patch_for
from stribeck.server.live import LiveSettings, settings_doc

pytestmark = pytest.mark.slow  # the module's server and node client: 8-13 s before its first test

CLIENT = Path(__file__).parent / "foxglove_client"
TOKEN = "s3cret-for-the-test"


def client_installed() -> Path:
    """The npm client's folder, its packages installed from the lock file if they are not yet."""
    if not (CLIENT / "node_modules" / "@foxglove" / "ws-protocol").is_dir():
        npm = shutil.which("npm")
        assert npm, "npm is needed for the Foxglove client check (node and npm are on the project's machines)"
        subprocess.run([npm, "ci", "--no-audit", "--no-fund"], cwd=CLIENT, check=True, capture_output=True)
    return CLIENT


@pytest.fixture(scope="module")
def seen(tmp_path_factory):
    """What the client saw, and the API's view afterwards: (client's JSON, params, events)."""
    folder, port = client_installed(), free_port()
    with running_server(tmp_path_factory.mktemp("fox"), foxglove_port=port, token=TOKEN) as (base, _):
        run = subprocess.run(
            ["node", "check.mjs", f"ws://127.0.0.1:{port}", TOKEN],
            cwd=folder,
            capture_output=True,
            text=True,
            timeout=90,
        )
        assert run.returncode == 0, run.stderr[-3000:]
        params = httpx.get(f"{base}/api/params").json()
        events = httpx.get(f"{base}/api/state").json()["events"]
    return json.loads(run.stdout), params, events


def test_every_channel_is_advertised_with_its_schema(seen):
    out, _, _ = seen
    assert set(out["channels"]) == {"/rig/signals", "/rig/state", "/rig/events", "/rig/params", "/rig/scene"}
    for topic in ("/rig/signals", "/rig/state", "/rig/events", "/rig/params"):
        assert out["channels"][topic]["encoding"] == "json"
        assert out["channels"][topic]["schemaEncoding"] == "jsonschema"
    assert out["channels"]["/rig/scene"]["schemaName"] == "foxglove.SceneUpdate"
    assert sorted(out["services"]) == ["ack_trip", "capture", "home", "load_paramset", "mode", "stop"]
    assert out["state"] >= 5 and out["scene"] >= 20


def test_signals_come_in_order_without_a_gap_in_simulated_time(seen):
    out, _, _ = seen
    rows = out["signals_t"]
    assert len(rows) > 2000  # more than 2 s of the rig at 1 ms
    for (ns0, t0), (ns1, t1) in itertools.pairwise(rows):
        assert math.isclose(t1 - t0, 1e-3, abs_tol=1e-9), (t0, t1)
        assert ns1 - ns0 == 1_000_000
    assert all(ns == round(t * 1e9) for ns, t in rows)  # the log time is the loop's simulated time


def test_parameters_go_through_the_validated_path_and_need_the_token(seen):
    out, params, events = seen
    assert out["params"]["all"]["/gains/nfl/kv"] == 500.0
    assert out["params"]["all"]["/session/token"] == ""  # never the token itself
    assert out["params"]["before-token"]["/gains/nfl/kv"] == 500.0  # refused: watched, not driven
    assert any("needs the token" in s for s in out["status"])
    assert out["params"]["token"]["/session/token"] == "accepted"
    assert out["params"]["good"]["/gains/nfl/kv"] == 37.5
    assert ["/gains/nfl/kv", 37.5] in out["updates"]  # published to the subscriber
    assert out["params"]["bad"]["/gains/nfl/kv"] == 37.5  # the server's value back
    assert any("kv" in s and "100000" in s for s in out["status"])
    assert params["gains"]["nfl"]["kv"] == 37.5
    changes = [c for e in events if e["kind"] == "params" and e.get("who") == "foxglove" for c in e["changes"]]
    assert [(c["name"], c["new"]) for c in changes] == [("gains.nfl.kv", 37.5)]
    assert [(c["name"], c["new"], c["who"]) for c in out["changes"]] == [("gains.nfl.kv", 37.5, "foxglove")]


def test_services_need_the_token_and_validate_their_request(seen):
    out, _, _events = seen
    assert not out["calls"]["stop1"]["ok"] and "token" in out["calls"]["stop1"]["message"]
    assert out["calls"]["stop2"]["ok"] and "applied_at_s" in json.loads(out["calls"]["stop2"]["data"])
    assert (
        not out["calls"]["mode3"]["ok"] and "'idle', 'identify', 'train' or 'track'" in out["calls"]["mode3"]["message"]
    )


def test_a_parameter_path_becomes_the_patch_that_sets_it():
    doc = settings_doc(LiveSettings())
    values = flatten(doc)
    assert values["/gains/nfl/kv"] == 500.0 and len(values["/network/W1"]) == 6
    assert patch_for("/gains/nfl/kv", 37.5, doc) == {"gains": {"nfl": {"kv": 37.5}}}
    assert patch_for("/network/W1", [1.0] * 6, doc) == {"network": {"W1": [[1.0, 1.0]] * 3}}
    assert patch_for("/network/mask", [1.0, 0.0] * 3, doc) == {"network": {"mask": [[1, 0]] * 3}}
    assert patch_for("/reference/kind", "sine", doc) == {"reference": {"kind": "sine"}}
    with pytest.raises(KeyError):
        patch_for("/rig/fidelity", "standin", doc)  # the rig is a document: the API's and the panel's


def test_signal_rows_keep_one_grid_across_blocks():
    import numpy as np

    t = np.arange(0, 200) * 1e-4
    blocks = [t[:37], t[37:120], t[120:]]
    rows = [r for b in blocks for r in signal_rows({"t": b, "omega": b * 2}, SIGNAL_STRIDES["1"])]
    assert [ns for ns, _ in rows] == [k * 1_000_000 for k in range(20)]
    assert rows[3][1] == {"t": t[30], "omega": t[30] * 2}


def test_events_after_the_last_seen_and_parameter_changes_by_name():
    a, b, c = ({"t_s": s, "kind": "mode", "to": "idle"} for s in (1.0, 2.0, 3.0))
    assert new_events([a, b], [a, b, c]) == [c] and new_events([], [a]) == [a] and new_events([c], [c]) == []
    change = {"t_s": 4.0, "kind": "params", "who": "api", "changes": [{"name": "gains.nfl.kv", "old": 1, "new": 2}]}
    assert event_messages(change) == (
        "/rig/params",
        [{"t": 4.0, "name": "gains.nfl.kv", "old": 1, "new": 2, "who": "api"}],
    )
    assert event_messages(a) == ("/rig/events", [{"t": 1.0, "kind": "mode", "detail": {"to": "idle"}}])
