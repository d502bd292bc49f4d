"""Websocket frames: the signals of the blocks since the last frame, decimated to a min/max
envelope so that no peak is lost, with the state snapshot.

Each block's envelope is computed once (:class:`EnvelopeCache`, used from the event loop
thread only) and shared by all clients; a frame merges the envelopes of its blocks.

What goes out on ``/ws`` is one of the typed messages at the end: :class:`Frame`,
:class:`Ack` or :class:`ErrorReply`, each with ``to_json()``.
"""

from __future__ import annotations

import json
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

import numpy as np
import orjson

from stribeck.core.trace import Trace
from stribeck.server.capture.engine import FINISHED
from stribeck.server.state import FRAME_FIELDS, LoopState

FRAME_SIGNALS = ("omega", "omega_ref", "error", "u", "friction_hat", "x", "theta")
BUCKETS_PER_BLOCK = 10
MAX_POINTS = 240
"""most envelope points per signal in one frame"""
FRAME_CAPTURES = 5
"""finished captures a frame's state lists (the newest; those still running are always there)"""


def frame_state(st: LoopState) -> dict:
    """The state as a websocket frame carries it (FRAME_FIELDS): what changes while one watches.
    Left out are the per-cycle RMS history (up to 200 cycles) and all but the newest
    FRAME_CAPTURES finished captures (the engine keeps 50): ``GET /api/state`` has both. With
    them, a frame's state grew eightfold over the first ten minutes of a soak, sent 30 times a
    second to every client (docs/performance.md)."""
    caps = st.captures
    keep = {c["id"] for c in caps if c["state"] in FINISHED}
    keep = set(sorted(keep)[-FRAME_CAPTURES:])
    out = {f: getattr(st, f) for f in FRAME_FIELDS}
    out["captures"] = [c for c in caps if c["state"] not in FINISHED or c["id"] in keep]
    return out


def envelope(t: np.ndarray, signals: dict[str, np.ndarray], n_buckets: int) -> dict:
    """Cut the samples into ``n_buckets`` runs: start time, min and max of each run."""
    n = t.size
    edges = np.linspace(0, n, min(n_buckets, n) + 1).astype(np.int64)[:-1]
    out = {"t": t[edges]}
    for k, v in signals.items():
        out[k] = (np.minimum.reduceat(v, edges), np.maximum.reduceat(v, edges))
    return out


def merge(envs: list[dict], max_points: int) -> dict:
    """Concatenate envelopes and, if there are too many points, envelope them again (arrays stay
    numpy: the frame is serialised by orjson, which writes them directly)."""
    t = np.concatenate([e["t"] for e in envs])
    names = [k for k in envs[0] if k != "t"]
    lo = {k: np.concatenate([e[k][0] for e in envs]) for k in names}
    hi = {k: np.concatenate([e[k][1] for e in envs]) for k in names}
    if t.size > max_points:
        edges = np.linspace(0, t.size, max_points + 1).astype(np.int64)[:-1]
        t = t[edges]
        lo = {k: np.minimum.reduceat(v, edges) for k, v in lo.items()}
        hi = {k: np.maximum.reduceat(v, edges) for k, v in hi.items()}
    return {"t": t, "signals": {k: {"min": lo[k], "max": hi[k]} for k in names}}


class EnvelopeCache:
    """Per-block envelopes, and the serialised state and signals of recent frames: clients
    that ask for the same blocks (they usually do) share one serialisation."""

    def __init__(self, size: int = 512) -> None:
        self._cache: OrderedDict[int, dict] = OrderedDict()
        self._size = size
        self._json: OrderedDict[tuple, str] = OrderedDict()

    def serialised(self, key: tuple, make) -> str:
        """``make()``'s JSON without its outer braces (the members alone), made once per key: each
        client's frame is then one concatenation, where a decode, a slice and a format per client
        made five short-lived copies of every 26 kB frame (heap churn; see docs/performance.md)."""
        out = self._json.get(key)
        if out is None:
            out = orjson.dumps(make(), option=orjson.OPT_SERIALIZE_NUMPY).decode()[1:-1]
            self._json[key] = out
            if len(self._json) > 32:
                self._json.popitem(last=False)
        return out

    def get(self, seq: int, trace: Trace) -> dict:
        env = self._cache.get(seq)
        if env is None:
            env = envelope(trace["t"], {k: trace[k] for k in FRAME_SIGNALS}, BUCKETS_PER_BLOCK)
            self._cache[seq] = env
            if len(self._cache) > self._size:
                self._cache.popitem(last=False)
        return env


def frame_signals(cache: EnvelopeCache, blocks: list[tuple[int, Trace]], names: tuple[str, ...]) -> dict:
    if not blocks:
        return {"t": [], "signals": {k: {"min": [], "max": []} for k in names}, "samples": 0}
    envs = [{"t": e["t"], **{k: e[k] for k in names}} for e in (cache.get(s, tr) for s, tr in blocks)]
    out = merge(envs, MAX_POINTS)
    out["samples"] = int(sum(len(tr) for _, tr in blocks))
    return out


@dataclass(frozen=True, slots=True)
class Frame:
    """One websocket frame: the client's counters, then the state and the signals. ``state`` and
    ``signals`` are JSON members without their braces, as :meth:`EnvelopeCache.serialised` made
    them once for all clients, so that a frame is one concatenation."""

    seq: int
    """the newest block the frame covers"""
    dropped_frames: int
    """frames this client lost so far because it read too slowly"""
    lost_blocks: int
    """blocks this client skipped so far (MAX_FRAME_BLOCKS at most per frame)"""
    state: str
    signals: str

    def to_json(self) -> str:
        head = orjson.dumps(
            {"type": "frame", "seq": self.seq, "dropped_frames": self.dropped_frames, "lost_blocks": self.lost_blocks}
        ).decode()
        return "".join((head[:-1], ',"state":{', self.state, "},", self.signals, "}"))


@dataclass(frozen=True, slots=True)
class Ack:
    """A command applied: its id, then what the loop answered (``applied_at_s`` and the details)."""

    id: str | int
    result: dict[str, Any]

    def to_json(self) -> str:
        return json.dumps({"type": "ack", "id": self.id, **self.result})


@dataclass(frozen=True, slots=True)
class ErrorReply:
    """A message refused: its id (None when the message had none that could be read) and why."""

    id: str | int | None
    detail: Any
    retry_after_s: float | None = None
    """where the client sent too fast: how long until it may send again [s]"""

    def to_json(self) -> str:
        extra = {} if self.retry_after_s is None else {"retry_after_s": round(self.retry_after_s, 4)}
        return json.dumps({"type": "error", "id": self.id, "detail": self.detail, **extra})


Reply = Ack | ErrorReply
