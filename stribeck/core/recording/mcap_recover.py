"""MCAP traces, the recovery of a file cut short: :func:`close_in_place` (after a write error,
with next to no free space) and :func:`recover` (a partial file left by a crash, rebuilt in a
new file). Either result is marked with a ``stribeck.recovery`` metadata record.
"""

from __future__ import annotations

import os
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, DataEnd, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from stribeck.core.errors import DataError
from stribeck.core.recording.mcap_read import MAGIC
from stribeck.core.recording.names import LIBRARY, METADATA_RECOVERY, TOPIC_STATE


def _records_end(fd: int) -> int:
    """Offset just past the last complete record of the data section (the DataEnd record,
    if the file has one, and anything after it, are left out)."""
    size = os.fstat(fd).st_size
    if size < len(MAGIC) or os.pread(fd, len(MAGIC), 0) != MAGIC:
        raise DataError("not an MCAP file (bad magic)")
    pos = len(MAGIC)
    while pos + 9 <= size:
        opcode, length = struct.unpack("<BQ", os.pread(fd, 9, pos))
        if opcode == Opcode.DATA_END or pos + 9 + length > size:
            break
        pos += 9 + length
    if pos == len(MAGIC):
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
    :func:`~stribeck.core.recording.mcap_read.info` and the readers go through it once.
    Returns its size [bytes]. Raises OSError when even that cannot be written (a read-only
    folder), DataError when nothing in it is complete."""
    tail = _record_bytes(DataEnd(data_section_crc=0), Footer(0, 0, 0)) + MAGIC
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


@dataclass
class _Readable:
    """The records of a partial file that read whole, in file order."""

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[Message] = field(default_factory=list)
    metadata: list[Metadata] = field(default_factory=list)
    attachments: list[Attachment] = field(default_factory=list)


def _read_readable(partial: Path) -> _Readable:
    got = _Readable()
    with open(partial, "rb") as f:
        try:
            for r in StreamReader(f, validate_crcs=True).records:
                match r:
                    case Schema():
                        got.schemas[r.id] = r
                    case Channel():
                        got.channels[r.id] = r
                    case Message():
                        got.messages.append(r)
                    case Metadata():
                        got.metadata.append(r)
                    case Attachment():
                        got.attachments.append(r)
        except Exception:  # the cut (a torn chunk, a bad CRC) ends the file: what read before it is kept
            pass
    return got


def _write_recovered(got: _Readable, w: Writer, source: str) -> int:
    """Write ``got`` into the started writer ``w``, then the recovery record; returns the
    number of /rig/state samples kept."""
    sid = {i: w.register_schema(s.name, s.encoding, s.data) for i, s in got.schemas.items()}
    cid = {
        i: w.register_channel(c.topic, c.message_encoding, sid.get(c.schema_id, 0), c.metadata)
        for i, c in got.channels.items()
    }
    for m in got.metadata:
        w.add_metadata(m.name, m.metadata)
    for a in got.attachments:
        w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
    state = {i for i, c in got.channels.items() if c.topic == TOPIC_STATE}
    kept = 0
    for m in got.messages:
        if m.channel_id in cid:
            w.add_message(cid[m.channel_id], m.log_time, m.data, m.publish_time, m.sequence)
            kept += m.channel_id in state
    w.add_metadata(
        METADATA_RECOVERY,
        {
            "recovered": "true",
            "from": source,
            "samples": str(kept),
            "recovered_at": time.strftime("%Y-%m-%dT%H:%M:%S"),
        },
    )
    return kept


def recover(partial: Path, out: Path) -> int:
    """Rebuild a readable MCAP from a partial one (a capture cut short by a crash): every
    record up to the last complete chunk, plus a recovery metadata record. ``out`` appears
    whole or not at all. Returns the number of /rig/state samples kept."""
    got = _read_readable(partial)
    tmp = Path(str(out) + ".tmp")
    with open(tmp, "wb") as g:
        w = Writer(g, compression=CompressionType.ZSTD)
        w.start(profile="", library=LIBRARY)
        kept = _write_recovered(got, w, Path(partial).name)
        w.finish()
    os.replace(tmp, out)
    return kept
