"""The Foxglove channels' topics, JSON schemas and messages: the loop's signals, its state, its
events and the applied parameter changes (as a capture's MCAP holds them), all in JSON."""

from __future__ import annotations

import json

import numpy as np

from stribeck.core.names import SIGNAL_UNITS
from stribeck.core.params import NOMINAL_RIG

TOPIC_SIGNALS = "/rig/signals"
TOPIC_STATE = "/rig/state"
TOPIC_EVENTS = "/rig/events"
TOPIC_PARAMS = "/rig/params"
TOPIC_SCENE = "/rig/scene"

SAMPLE_S = NOMINAL_RIG.dt_s
"""the loop's step [s]"""
SIGNAL_STRIDES = {"1": 10, "10": 100, "max": 1000}
"""/rig/signals carries every n-th loop sample, by the pace asked for: one message per 1 ms of
simulated time at x1, per 10 ms at x10, per 100 ms at max (about 1000, 1000 and 100-500 a
wall second)"""


def _schema(title: str, props: dict, required: list[str]) -> bytes:
    doc = {"title": title, "type": "object", "properties": props, "required": required}
    return json.dumps(doc).encode()


def _number(unit: str, what: str = "") -> dict:
    return {"type": "number", "description": f"{what} [{unit}]".strip()}


SIGNALS_SCHEMA = _schema(
    "stribeck.Signals",
    {name: _number(unit or "-") for name, unit in SIGNAL_UNITS.items()},
    ["t"],
)
STATE_SCHEMA = _schema(
    "stribeck.RigState",
    {
        "t": _number("s", "the loop's simulated time"),
        "mode": {"type": "string"},
        "activity": {"type": ["string", "null"]},
        "controller": {"type": "string"},
        "speed": {"type": "string"},
        "tripped": {"type": "boolean"},
        "trip": {"type": ["object", "null"], "description": "reason, detail, at_s [s]"},
        "cycle_rms_rps": {"type": ["number", "null"], "description": "the last cycle's RMS error [rps]"},
        "mean_cycle_rms_rps": {"type": ["number", "null"], "description": "[rps]"},
        "cycles": {"type": "integer"},
        "realtime_factor": _number("-", "simulated seconds per wall second"),
        "lateness_p99_ms": _number("ms"),
    },
    ["t", "mode", "controller"],
)
EVENT_SCHEMA = _schema(
    "stribeck.Event",
    {"t": _number("s"), "kind": {"type": "string"}, "detail": {"type": "object"}},
    ["t", "kind"],
)
PARAM_SCHEMA = _schema(
    "stribeck.ParamChange",
    {"t": _number("s"), "name": {"type": "string"}, "old": {}, "new": {}, "who": {"type": "string"}},
    ["t", "name", "new"],
)


def signal_rows(signals: dict[str, np.ndarray], stride: int) -> list[tuple[int, dict]]:
    """(log time [ns], message) for each sample of a block whose index is a multiple of
    ``stride``: the samples on the same grid whatever the block, so none is skipped or doubled."""
    t = signals["t"]
    k = np.rint(t / SAMPLE_S).astype(np.int64)
    keep = np.flatnonzero(k % stride == 0)
    names = [n for n in signals if n in SIGNAL_UNITS]
    cols = {n: signals[n][keep].tolist() for n in names}
    ns = np.rint(t[keep] * 1e9).astype(np.int64).tolist()
    return [(ns[i], {n: cols[n][i] for n in names}) for i in range(len(keep))]


def state_message(state) -> dict:
    """/rig/state from a :class:`~stribeck.server.state.LoopState`."""
    return {
        "t": state.sim_time_s,
        "mode": state.mode,
        "activity": state.activity,
        "controller": state.controller,
        "speed": state.speed,
        "tripped": state.trip is not None,
        "trip": state.trip,
        "cycle_rms_rps": state.cycle_rms_rps,
        "mean_cycle_rms_rps": state.mean_cycle_rms_rps,
        "cycles": state.cycles,
        "realtime_factor": state.realtime_factor,
        "lateness_p99_ms": state.lateness_p99_ms,
    }


def event_messages(event: dict) -> tuple[str, list[dict]]:
    """The topic and messages of one loop event: a parameter change per changed setting on
    /rig/params (as a capture's /params topic holds them), anything else on /rig/events."""
    t = event["t_s"]
    if event["kind"] == "params":
        who = event.get("who", "")
        return TOPIC_PARAMS, [{"t": t, **c, "who": who} for c in event.get("changes", [])]
    detail = {k: v for k, v in event.items() if k not in ("t_s", "kind")}
    return TOPIC_EVENTS, [{"t": t, "kind": event["kind"], "detail": detail}]


def new_events(seen: list[dict], now: list[dict]) -> list[dict]:
    """The events of ``now`` (the state's last ones, oldest first) after those of ``seen``."""
    if not seen:
        return list(now)
    last = seen[-1]
    for i in range(len(now) - 1, -1, -1):
        if now[i] == last:
            return now[i + 1 :]
    return list(now)  # more new ones than the state keeps: all it has
