"""The state snapshot is a typed model: ``GET /api/state`` answers exactly its fields, the
OpenAPI document describes each of them, and a websocket frame's state is the declared subset."""

import json
import tempfile
from pathlib import Path

import httpx
from serverutil import running_server
from websockets.sync.client import connect

from stribeck.server.state import FIELDS, FRAME_FIELDS, FRAME_LEAVES_OUT, LoopState


def test_the_state_answers_its_model_and_the_schema_describes_every_field():
    with running_server(Path(tempfile.mkdtemp())) as (base, _):
        st = httpx.get(f"{base}/api/state").json()
        doc = httpx.get(f"{base}/openapi.json").json()
        with connect(base.replace("http", "ws", 1) + "/ws") as ws:
            frame = next(f for f in (json.loads(ws.recv()) for _ in range(5)) if f.get("type") == "frame")
    assert list(st) == list(FIELDS)
    assert st["mode"] == "idle" and isinstance(st["signals"]["omega"], float) and st["clients"] == []
    schema = doc["paths"]["/api/state"]["get"]["responses"]["200"]["content"]["application/json"]["schema"]
    props = doc["components"]["schemas"][schema["$ref"].rsplit("/", 1)[1]]["properties"]
    assert list(props) == list(FIELDS)
    assert not [k for k, v in props.items() if not v.get("description")], "fields without a description"
    assert set(frame["state"]) == set(FRAME_FIELDS) and not set(FRAME_LEAVES_OUT) & set(frame["state"])


def test_a_snapshot_is_frozen_and_replaced_whole():
    fields = dict.fromkeys(FIELDS)
    st = LoopState(**{**fields, "mode": "idle", "captures": []})
    moved = st.replace(mode="track")
    assert (st.mode, moved.mode) == ("idle", "track") and moved.captures is st.captures
    try:
        st.mode = "track"  # type: ignore[misc]
    except AttributeError:
        return
    raise AssertionError("a snapshot must not change once published")
