"""Structural checks of an MCAP file, with the mcap library's own stream reader."""

from pathlib import Path

from mcap.records import Channel, DataEnd, Footer, Header, Message, Schema, Statistics
from mcap.stream_reader import StreamReader

MAGIC = b"\x89MCAP0\r\n"


def check_structure(path: Path) -> dict:
    raw = Path(path).read_bytes()
    assert raw[:8] == MAGIC and raw[-8:] == MAGIC, "magic at both ends"
    with open(path, "rb") as f:
        records = list(StreamReader(f, validate_crcs=True).records)
    assert isinstance(records[0], Header) and isinstance(records[-1], Footer), "header first, footer last"
    kinds = [type(r) for r in records]
    data_end = kinds.index(DataEnd)
    schemas = {r.id for r in records if isinstance(r, Schema)}
    assert all(r.id != 0 for r in records if isinstance(r, Schema)), "schema ids are nonzero"
    channels = {r.id: r for r in records[:data_end] if isinstance(r, Channel)}
    assert all(c.schema_id in schemas for c in channels.values()), "every channel's schema exists"
    messages = [r for r in records[:data_end] if isinstance(r, Message)]
    last: dict[int, int] = {}
    for m in messages:
        assert m.channel_id in channels
        assert m.log_time >= last.get(m.channel_id, -1), "log times monotonic per channel"
        last[m.channel_id] = m.log_time
    (stats,) = [r for r in records[data_end:] if isinstance(r, Statistics)]
    assert stats.message_count == len(messages)
    for cid in channels:
        assert stats.channel_message_counts.get(cid, 0) == sum(m.channel_id == cid for m in messages)
    if messages:
        assert stats.message_start_time == min(m.log_time for m in messages)
        assert stats.message_end_time == max(m.log_time for m in messages)
    return {"messages": len(messages), "channels": {c.topic: c for c in channels.values()}}
