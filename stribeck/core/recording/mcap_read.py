"""MCAP traces, the reader: :func:`read_recording` (everything a recording holds),
:func:`info` (what it holds, like ``mcap info``) and :func:`csv_meta`. Every malformed file
raises :class:`~stribeck.core.errors.DataError`; a file closed in place after a write error (no
summary) is read through once. The writer is :mod:`stribeck.core.recording.mcap_write`.
"""

from __future__ import annotations

import json
import os
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.decoder import DecoderFactory
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from zstandard import ZstdError

from stribeck.core.errors import DataError
from stribeck.core.recording.names import METADATA_RECORDING, METADATA_RECOVERY, TOPIC_EVENTS, TOPIC_PARAMS, TOPIC_STATE
from stribeck.core.trace import Trace

MAGIC = b"\x89MCAP0\r\n"
"""the first (and last) 8 bytes of an MCAP file"""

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
    if head != MAGIC:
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


class _Columns:
    """The /rig/state samples gathered, signal by signal, in memory."""

    def __init__(self) -> None:
        self.cols: dict[str, list] = {}

    def add(self, doc: dict) -> None:
        for k, v in doc.items():
            self.cols.setdefault(k, []).append(v)

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v, dtype=float) for k, v in self.cols.items()}

    def close(self) -> None:
        pass


SPILL_BLOCK = 65_536
"""samples gathered before they are written out (:class:`_Spill`)"""


class _Spill(_Columns):
    """The /rig/state samples written to raw float64 files in ``folder`` every SPILL_BLOCK
    samples and read back as memory maps: the memory taken stays a block's, however long the
    recording."""

    def __init__(self, folder: Path) -> None:
        super().__init__()
        self.folder, self.files = Path(folder), {}

    def add(self, doc: dict) -> None:
        super().add(doc)
        if len(self.cols.get("t", ())) >= SPILL_BLOCK:
            self._flush()

    def _flush(self) -> None:
        for k, v in self.cols.items():
            if k not in self.files:  # numbered, not named: a foreign file's names reach no path
                self.files[k] = open(self.folder / f"{len(self.files)}.f64", "wb")  # noqa: SIM115
            np.asarray(v, dtype=float).tofile(self.files[k])
        self.cols = {}

    def arrays(self) -> dict[str, np.ndarray]:
        self._flush()
        self.close()
        return {k: np.memmap(f.name, dtype=float, mode="r") if os.path.getsize(f.name) else np.zeros(0)
                for k, f in self.files.items()}  # fmt: skip

    def close(self) -> None:
        for f in self.files.values():
            f.close()


def read_recording(path: Path, spill_to: Path | None = None) -> Recording:
    """Everything a recording holds; ``trace`` has the /rig/state signals on one time base.
    With ``spill_to`` (a folder the caller removes) the signals are memory maps of files there."""
    with _open(path) as f:
        cols = _Columns() if spill_to is None else _Spill(spill_to)
        try:
            reader = make_reader(f, decoder_factories=[JsonDecoderFactory()])
            rec = Recording(Trace({}))
            for _, channel, _msg, doc in reader.iter_decoded_messages(log_time_order=True):
                if channel.topic == TOPIC_STATE:
                    cols.add(doc)
                elif channel.topic == TOPIC_PARAMS:
                    rec.params.append(doc)
                elif channel.topic == TOPIC_EVENTS:
                    rec.events.append(doc)
            rec.metadata = {m.name: _decode_meta(m.metadata) for m in reader.iter_metadata()}
            rec.attachments = {a.name: a.data for a in reader.iter_attachments()}
            signals = cols.arrays()
        except READ_ERRORS as exc:
            raise DataError(f"{path} is not a readable MCAP recording: {exc}") from None
        finally:
            cols.close()
    rec.trace = Trace(
        signals,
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
