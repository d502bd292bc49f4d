"""MCAP traces, the writer: JSON-schema encoded messages (Foxglove plots ``/rig/state.omega``
directly), log time = simulated time [ns], zstd chunks, summary with statistics and indexes.

:class:`TraceWriter` writes one file, streamed, in chunks about ``chunk_s`` of samples long,
with unbuffered writes so a killed process leaves every finished chunk on disk. The reader is
:mod:`stribeck.core.recording.mcap_read`, the recovery of a partial file
:mod:`stribeck.core.recording.mcap_recover`.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np
import orjson
from mcap.writer import CompressionType, Writer

from stribeck.core.names import SIGNAL_UNITS
from stribeck.core.recording.names import (
    ATTACHMENT_PARAMS,
    LIBRARY,
    METADATA_RECORDING,
    METADATA_RECOVERY,
    SCHEMA_EVENT,
    SCHEMA_PARAM,
    SCHEMA_STATE,
    TOPIC_EVENTS,
    TOPIC_PARAMS,
    TOPIC_STATE,
)


def state_schema(signals: list[str]) -> bytes:
    props = {s: {"type": "number", "description": f"[{SIGNAL_UNITS.get(s, '')}]"} for s in ["t", *signals]}
    return json.dumps({"title": SCHEMA_STATE, "type": "object", "properties": props}).encode()


PARAM_SCHEMA = json.dumps(
    {
        "title": SCHEMA_PARAM,
        "type": "object",
        "properties": {
            "t": {"type": "number", "description": "[s]"},
            "name": {"type": "string"},
            "old": {},
            "new": {},
            "who": {"type": "string"},
        },
    }
).encode()
EVENT_SCHEMA = json.dumps(
    {
        "title": SCHEMA_EVENT,
        "type": "object",
        "properties": {"t": {"type": "number", "description": "[s]"}, "kind": {"type": "string"}, "detail": {}},
    }
).encode()


def _meta(doc: dict) -> dict[str, str]:
    """MCAP metadata values are strings: nested values as JSON."""
    return {k: v if isinstance(v, str) else json.dumps(v) for k, v in doc.items()}


class _DirectStream:
    """Writes go straight to the kernel (no user-space buffer), so a killed process leaves
    every record it wrote on disk. Not an ``io.RawIOBase``: mcap would wrap that in a
    BufferedWriter."""

    def __init__(self, path: Path) -> None:
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self._pos = 0

    def write(self, data) -> int:
        view = memoryview(data)
        while view:
            n = os.write(self._fd, view)
            view = view[n:]
        self._pos += len(data)
        return len(data)

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        pass

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1

    @property
    def fd(self) -> int:
        return self._fd


class TraceWriter:
    """One MCAP recording of ``signals`` (plus ``t``), written as samples arrive."""

    def __init__(
        self,
        path: Path,
        signals: list[str],
        metadata: dict,
        attachment: dict | None = None,
        chunk_s: float = 0.5,
        sample_rate_hz: float = 1e4,
    ) -> None:
        self.path = Path(path)
        self.signals = list(signals)
        self._f = _DirectStream(self.path)
        per_sample = 24 + 24 * len(self.signals)  # JSON bytes, roughly
        self._w = Writer(
            self._f, chunk_size=max(4096, int(per_sample * sample_rate_hz * chunk_s)), compression=CompressionType.ZSTD
        )
        self._w.start(profile="", library=LIBRARY)
        self._state = self._w.register_channel(
            TOPIC_STATE, "json", self._w.register_schema(SCHEMA_STATE, "jsonschema", state_schema(self.signals))
        )
        self._params = self._w.register_channel(
            TOPIC_PARAMS, "json", self._w.register_schema(SCHEMA_PARAM, "jsonschema", PARAM_SCHEMA)
        )
        self._events = self._w.register_channel(
            TOPIC_EVENTS, "json", self._w.register_schema(SCHEMA_EVENT, "jsonschema", EVENT_SCHEMA)
        )
        self._w.add_metadata(METADATA_RECORDING, _meta(metadata))
        if attachment is not None:
            now = time.time_ns()
            self._w.add_attachment(now, now, ATTACHMENT_PARAMS, "application/json", json.dumps(attachment).encode())
        self.samples = 0
        self.last_t_ns = 0

    def write_samples(self, t_ns: np.ndarray, columns: dict[str, np.ndarray]) -> None:
        """One message per sample; ``t_ns`` simulated time [ns], columns named as ``signals``."""
        names = ["t", *self.signals]
        rows = np.column_stack([t_ns * 1e-9, *(columns[s] for s in self.signals)]).tolist()
        add, ch = self._w.add_message, self._state
        for tn, row in zip(t_ns.tolist(), rows, strict=True):
            add(ch, tn, orjson.dumps(dict(zip(names, row, strict=True))), tn)
        self.samples += len(rows)
        if rows:
            self.last_t_ns = int(t_ns[-1])

    def write_param(self, t_ns: int, name: str, old, new, who: str) -> None:
        doc = {"t": t_ns * 1e-9, "name": name, "old": old, "new": new, "who": who}
        self._w.add_message(self._params, t_ns, orjson.dumps(doc), t_ns)

    def write_event(self, t_ns: int, kind: str, detail: dict | None = None) -> None:
        doc = {"t": t_ns * 1e-9, "kind": kind, "detail": detail or {}}
        self._w.add_message(self._events, t_ns, orjson.dumps(doc), t_ns)

    def finish(self, close: bool = True) -> None:
        """Write the summary and the footer; ``close=False`` keeps the file open (see :attr:`fd`)."""
        self._w.finish()
        if close:
            self._f.close()

    @property
    def fd(self) -> int:
        """the open file's descriptor (-1 once closed): what the disk holds stays readable
        through it after the folder was removed"""
        return self._f.fd

    def mark_partial(self, detail: dict[str, str]) -> None:
        """Say in the file that it was cut short (``stribeck.recovery``, as a recovered file)."""
        self._w.add_metadata(METADATA_RECOVERY, {**detail, "recovered": "true"})

    def abandon(self) -> None:
        """Close the file without finishing it (after a write error: see
        :func:`~stribeck.core.recording.mcap_recover.close_in_place`)."""
        self._f.close()
