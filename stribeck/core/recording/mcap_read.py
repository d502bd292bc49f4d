"""MCAP traces: JSON-schema encoded messages (Foxglove plots ``/rig/state.omega`` directly),
log time = simulated time [ns], zstd chunks, summary with statistics and indexes.

Writer: :class:`TraceWriter` (one file, streamed, chunks about ``chunk_s`` of samples long,
unbuffered writes so a killed process leaves every finished chunk on disk). Reader:
:func:`read_recording`, :func:`info`. Recovery of a partial file: :func:`recover`.
"""

from __future__ import annotations

import json
import os
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import orjson
from mcap.data_stream import RecordBuilder
from mcap.decoder import DecoderFactory
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer
from zstandard import ZstdError

from stribeck.core.errors import DataError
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
from stribeck.core.trace import Trace

READ_ERRORS = (
    McapError,
    ValueError,
    EOFError,
    KeyError,
    IndexError,
    TypeError,
    OverflowError,
    struct.error,
    ZstdError,
    OSError,
)
"""what mcap's reader (and zstd, and JSON) raise on a malformed file: each becomes a DataError
(found by tests/fuzz_readers.py)"""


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
        """Close the file without finishing it (after a write error: see :func:`close_in_place`)."""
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


class _ClampedFile:
    """A file whose ``read(n)`` never asks for more than is left: a corrupt record length
    would otherwise make mcap's reader allocate that many bytes (MemoryError, or worse). Not
    an ``io`` class: mcap would wrap that in a buffer of its own."""

    def __init__(self, path: Path) -> None:
        self._f = open(path, "rb")  # noqa: SIM115 -- closed by close()
        self._size = os.fstat(self._f.fileno()).st_size

    def read(self, n: int = -1) -> bytes:
        if n is not None and n > 0:
            n = min(n, max(0, self._size - self._f.tell()))
            if n == 0:
                return b""
        return self._f.read(n)

    def seek(self, offset: int, whence: int = 0) -> int:
        return self._f.seek(offset, whence)

    def tell(self) -> int:
        return self._f.tell()

    def seekable(self) -> bool:
        return True

    def readable(self) -> bool:
        return True

    def close(self) -> None:
        self._f.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _open(path: Path):
    path = Path(path)
    try:
        f = _ClampedFile(path)  # caller closes
    except OSError as exc:
        raise DataError(f"cannot open recording {path}: {exc.strerror}") from None
    head = f.read(8)
    f.seek(0)
    if head != b"\x89MCAP0\r\n":
        f.close()
        raise DataError(f"{path} is not an MCAP file (bad magic)")
    return f


def _obj(v) -> dict:
    """A metadata value that should be a JSON object (a foreign or damaged file may hold anything)."""
    return v if isinstance(v, dict) else {}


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
        except READ_ERRORS as exc:
            raise DataError(f"{path} is not a readable MCAP recording: {exc}") from None
    rec.trace = Trace(
        {k: np.asarray(v, dtype=float) for k, v in cols.items()},
        {"source": "stribeck", **_obj(rec.metadata.get(METADATA_RECORDING))},
    )
    return rec


def csv_meta(rec: Recording) -> dict:
    """The interchange CSV's metadata lines for a recording."""
    m = _obj(rec.metadata.get(METADATA_RECORDING))
    out = {"source": str(m.get("source", "sim"))}
    if m.get("protocol"):
        out["protocol"] = str(m["protocol"])
    if isinstance(m.get("controller"), str) and m["controller"]:
        out["controller"] = m["controller"]
        gains = _obj(m.get("gains")).get(m["controller"])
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
                f.seek(0)
                return {"name": path.name, "size_bytes": path.stat().st_size, **_scan_info(f, path)}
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
        except READ_ERRORS as exc:
            raise DataError(f"{path} is not a readable MCAP recording: {exc}") from None
    samples = next((t["messages"] for t in topics if t["topic"] == TOPIC_STATE), 0)
    rec_meta = _obj(meta.get(METADATA_RECORDING))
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
        "label": _obj(rec_meta.get("capture")).get("label", ""),
        "created": rec_meta.get("created", ""),
        "recovered": METADATA_RECOVERY in meta,
        "partial": METADATA_RECOVERY in meta,  # cut short: by a crash, a full disk, a removed folder
        "metadata": meta,
    }


def _scan_info(f, path: Path) -> dict:
    """:func:`info` of a file without a summary (closed in place after a write error), read
    through once."""
    channels: dict[int, Channel] = {}
    schemas: dict[int, Schema] = {}
    counts: dict[int, int] = {}
    meta: dict = {}
    library, t0, t1, n = "", None, None, 0
    complete = False
    for r in StreamReader(f, validate_crcs=True).records:
        if isinstance(r, Header):
            library = r.library
        elif isinstance(r, Schema):
            schemas[r.id] = r
        elif isinstance(r, Channel):
            channels[r.id] = r
        elif isinstance(r, Metadata):
            meta[r.name] = _decode_meta(r.metadata)
        elif isinstance(r, Message):
            counts[r.channel_id] = counts.get(r.channel_id, 0) + 1
            t0 = r.log_time if t0 is None else min(t0, r.log_time)
            t1 = r.log_time if t1 is None else max(t1, r.log_time)
            n += 1
        elif isinstance(r, Footer):
            complete = True
    if not complete:
        raise DataError(f"{path} is not a finished MCAP (an interrupted capture? it is recovered on the next start)")
    topics = [
        {
            "topic": ch.topic,
            "schema": schemas[ch.schema_id].name if ch.schema_id in schemas else None,
            "messages": counts.get(cid, 0),
        }
        for cid, ch in sorted(channels.items())
    ]
    rec_meta = _obj(meta.get(METADATA_RECORDING))
    t0, t1 = t0 or 0, t1 or 0
    return {
        "library": library,
        "topics": topics,
        "messages": n,
        "start_s": t0 * 1e-9,
        "end_s": t1 * 1e-9,
        "duration_s": (t1 - t0) * 1e-9,
        "samples": next((t["messages"] for t in topics if t["topic"] == TOPIC_STATE), 0),
        "label": _obj(rec_meta.get("capture")).get("label", ""),
        "created": rec_meta.get("created", ""),
        "recovered": METADATA_RECOVERY in meta,
        "partial": METADATA_RECOVERY in meta,  # cut short: by a crash, a full disk, a removed folder
        "metadata": meta,
    }


_MAGIC = b"\x89MCAP0\r\n"


def _records_end(fd: int) -> int:
    """Offset just past the last complete record of the data section (the DataEnd record,
    if the file has one, and anything after it, are left out)."""
    size = os.fstat(fd).st_size
    if size < len(_MAGIC) or os.pread(fd, len(_MAGIC), 0) != _MAGIC:
        raise DataError("not an MCAP file (bad magic)")
    pos = len(_MAGIC)
    while pos + 9 <= size:
        opcode, length = struct.unpack("<BQ", os.pread(fd, 9, pos))
        if opcode == Opcode.DATA_END or pos + 9 + length > size:
            break
        pos += 9 + length
    if pos == len(_MAGIC):
        raise DataError("no complete record (not even the header)")
    return pos


def _record_bytes(*records) -> bytes:
    b = RecordBuilder()
    for r in records:
        r.write(b)
    return b.end()


def _write_at(fd: int, data: bytes, pos: int) -> None:
    view = memoryview(data)
    while view:
        n = os.pwrite(fd, view, pos)
        view, pos = view[n:], pos + n


def close_in_place(path: Path, detail: dict[str, str]) -> int:
    """Make a partial MCAP readable where it lies, with next to no free space (a full disk):
    cut it back to its last complete record, then append a metadata record
    (``stribeck.recovery``, with ``detail``) if it fits, and the DataEnd and
    Footer records and the closing magic (50 bytes; the cut freed at least that much unless
    the last record ended exactly at the disk's end). The file then has no summary:
    :func:`info` and the readers go through it once. Returns its size [bytes]. Raises
    OSError when even that cannot be written (a read-only folder), DataError when nothing
    in it is complete."""
    tail = _record_bytes(DataEnd(data_section_crc=0), Footer(0, 0, 0)) + _MAGIC
    meta = _record_bytes(Metadata(METADATA_RECOVERY, {**detail, "recovered": "true"}))
    fd = os.open(path, os.O_RDWR)
    try:
        end = _records_end(fd)
        os.ftruncate(fd, end)
        try:
            _write_at(fd, meta + tail, end)
            end += len(meta)
        except OSError:
            os.ftruncate(fd, end)
            _write_at(fd, tail, end)
        os.fsync(fd)
        return end + len(tail)
    finally:
        os.close(fd)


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
