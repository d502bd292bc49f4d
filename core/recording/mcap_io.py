"""MCAP traces: JSON-schema encoded messages (Foxglove plots ``/rig/state.omega`` directly),
log time = simulated time [ns], zstd chunks, summary with statistics and indexes.

Writer: :class:`TraceWriter` (one file, streamed, chunks about ``chunk_s`` of samples long,
unbuffered writes so a killed process leaves every finished chunk on disk). Reader:
:func:`read_recording`, :func:`info`. Recovery of a partial file: :func:`recover`.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import orjson
from mcap.decoder import DecoderFactory
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from core.errors import DataError
from core.names import SIGNAL_UNITS
from core.recording.names import (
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
from core.trace import Trace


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
        os.close(self._fd)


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

    def finish(self) -> None:
        self._w.finish()
        self._f.close()


class JsonDecoderFactory(DecoderFactory):
    """mcap's reader has no JSON decoder of its own."""

    def decoder_for(self, message_encoding: str, schema):
        return json.loads if message_encoding == "json" else None


@dataclass
class Recording:
    trace: Trace
    params: list[dict] = field(default_factory=list)
    events: list[dict] = field(default_factory=list)
    metadata: dict[str, dict] = field(default_factory=dict)
    attachments: dict[str, bytes] = field(default_factory=dict)


def _open(path: Path):
    path = Path(path)
    try:
        f = open(path, "rb")  # noqa: SIM115 -- caller closes
    except OSError as exc:
        raise DataError(f"cannot open recording {path}: {exc.strerror}") from None
    head = f.read(8)
    f.seek(0)
    if head != b"\x89MCAP0\r\n":
        f.close()
        raise DataError(f"{path} is not an MCAP file (bad magic)")
    return f


def _decode_meta(m: dict[str, str]) -> dict:
    out = {}
    for k, v in m.items():
        try:
            out[k] = json.loads(v)
        except ValueError:
            out[k] = v
    return out


def read_recording(path: Path) -> Recording:
    """Everything a recording holds; ``trace`` has the /rig/state signals on one time base."""
    with _open(path) as f:
        try:
            reader = make_reader(f, decoder_factories=[JsonDecoderFactory()])
            cols: dict[str, list] = {}
            rec = Recording(Trace({}))
            for _, channel, _msg, doc in reader.iter_decoded_messages(log_time_order=True):
                if channel.topic == TOPIC_STATE:
                    for k, v in doc.items():
                        cols.setdefault(k, []).append(v)
                elif channel.topic == TOPIC_PARAMS:
                    rec.params.append(doc)
                elif channel.topic == TOPIC_EVENTS:
                    rec.events.append(doc)
            rec.metadata = {m.name: _decode_meta(m.metadata) for m in reader.iter_metadata()}
            rec.attachments = {a.name: a.data for a in reader.iter_attachments()}
        except (McapError, ValueError, EOFError, KeyError) as exc:
            raise DataError(f"{path} is not a readable MCAP recording: {exc}") from None
    rec.trace = Trace(
        {k: np.asarray(v, dtype=float) for k, v in cols.items()},
        {"source": "stribeck", **rec.metadata.get(METADATA_RECORDING, {})},
    )
    return rec


def csv_meta(rec: Recording) -> dict:
    """The interchange CSV's metadata lines for a recording."""
    m = rec.metadata.get(METADATA_RECORDING, {})
    out = {"source": m.get("source", "sim")}
    if m.get("protocol"):
        out["protocol"] = m["protocol"]
    if m.get("controller"):
        out["controller"] = m["controller"]
        gains = (m.get("gains") or {}).get(m["controller"])
        if gains:
            out["gains"] = gains
    return out


def info(path: Path) -> dict:
    """What a recording holds, like ``mcap info``: topics, schemas, counts, start, end."""
    path = Path(path)
    with _open(path) as f:
        try:
            reader = make_reader(f)
            summary = reader.get_summary()
            if summary is None or summary.statistics is None:
                raise DataError(f"{path} has no summary (an unfinished capture? it is recovered on the next start)")
            st = summary.statistics
            topics = []
            for cid, ch in sorted(summary.channels.items()):
                schema = summary.schemas.get(ch.schema_id)
                topics.append(
                    {
                        "topic": ch.topic,
                        "schema": schema.name if schema else None,
                        "messages": st.channel_message_counts.get(cid, 0),
                    }
                )
            meta = {m.name: _decode_meta(m.metadata) for m in reader.iter_metadata()}
            header = reader.get_header()
        except McapError as exc:
            raise DataError(f"{path} is not a readable MCAP recording: {exc}") from None
    samples = next((t["messages"] for t in topics if t["topic"] == TOPIC_STATE), 0)
    rec_meta = meta.get(METADATA_RECORDING, {})
    return {
        "name": path.name,
        "size_bytes": path.stat().st_size,
        "library": header.library,
        "topics": topics,
        "messages": st.message_count,
        "start_s": st.message_start_time * 1e-9,
        "end_s": st.message_end_time * 1e-9,
        "duration_s": (st.message_end_time - st.message_start_time) * 1e-9,
        "samples": samples,
        "label": (rec_meta.get("capture") or {}).get("label", ""),
        "created": rec_meta.get("created", ""),
        "recovered": METADATA_RECOVERY in meta,
        "metadata": meta,
    }


def recover(partial: Path, out: Path) -> int:
    """Rebuild a readable MCAP from a partial one (a capture cut short by a crash): every
    record up to the last complete chunk, plus a recovery metadata record. Returns the
    number of /rig/state samples kept."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    messages: list[Message] = []
    metadata: list[Metadata] = []
    attachments: list[Attachment] = []
    with open(partial, "rb") as f:
        try:
            for r in StreamReader(f, validate_crcs=True).records:
                if isinstance(r, Schema):
                    schemas[r.id] = r
                elif isinstance(r, Channel):
                    channels[r.id] = r
                elif isinstance(r, Message):
                    messages.append(r)
                elif isinstance(r, Metadata):
                    metadata.append(r)
                elif isinstance(r, Attachment):
                    attachments.append(r)
        except Exception:
            pass
    tmp = Path(str(out) + ".tmp")
    with open(tmp, "wb") as g:
        w = Writer(g, compression=CompressionType.ZSTD)
        w.start(profile="", library=LIBRARY)
        sid = {i: w.register_schema(s.name, s.encoding, s.data) for i, s in schemas.items()}
        cid = {
            i: w.register_channel(c.topic, c.message_encoding, sid.get(c.schema_id, 0), c.metadata)
            for i, c in channels.items()
        }
        for m in metadata:
            w.add_metadata(m.name, m.metadata)
        for a in attachments:
            w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        state = {i for i, c in channels.items() if c.topic == TOPIC_STATE}
        kept = 0
        for m in messages:
            if m.channel_id in cid:
                w.add_message(cid[m.channel_id], m.log_time, m.data, m.publish_time, m.sequence)
                kept += m.channel_id in state
        w.add_metadata(
            METADATA_RECOVERY,
            {
                "recovered": "true",
                "from": Path(partial).name,
                "samples": str(kept),
                "recovered_at": time.strftime("%Y-%m-%dT%H:%M:%S"),
            },
        )
        w.finish()
    os.replace(tmp, out)
    return kept
