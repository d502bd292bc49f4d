"""A recording as ASAM MDF 4 (asammdf), as CANape, ControlDesk and asammdf's own viewer read it:
the rig's signals in one channel group on their time master [s], each with its unit; the
parameter changes and the events in groups of their own at their simulated times; the
recording's metadata in the file header's common properties."""

from __future__ import annotations

import json
from pathlib import Path
from xml.sax.saxutils import escape, quoteattr

import numpy as np

from stribeck.core.recording.mcap_read import Recording
from stribeck.core.recording.names import TOPIC_EVENTS, TOPIC_PARAMS, TOPIC_STATE

MDF_VERSION = "4.10"
PARAM_FIELDS = ("name", "old", "new", "who")
"""a parameter change's channels (its time is the group's master); old and new as JSON text"""
EVENT_FIELDS = ("kind", "detail")


def as_text(v) -> str:
    """A value as a text cell: text as it is, anything else as compact JSON."""
    return v if isinstance(v, str) else json.dumps(v, separators=(",", ":"))


def header_comment(metadata: dict[str, dict]) -> str:
    """The HD block's XML: each metadata record's fields as common properties named
    ``record.field``, values as text (JSON where they are not text)."""
    props = "".join(
        f"<e name={quoteattr(f'{record}.{key}')}>{escape(as_text(value))}</e>"
        for record, fields in metadata.items()
        for key, value in fields.items()
    )
    return f"<HDcomment><TX>stribeck recording</TX><common_properties>{props}</common_properties></HDcomment>"


def _strings(rows: list[dict], key: str) -> np.ndarray:
    return np.array([as_text(r.get(key)).encode() for r in rows])


def _table(mdf, rows: list[dict], fields: tuple[str, ...], topic: str) -> None:
    """``rows`` (each with its ``t`` [s]) as a channel group of text channels."""
    from asammdf import Signal

    if not rows:
        return
    t = np.array([float(r["t"]) for r in rows])
    sigs = [Signal(_strings(rows, k), t, name=f"{topic.strip('/')}.{k}", encoding="utf-8") for k in fields]
    mdf.append(sigs, comment=topic)


BLOCK = 65_536
"""samples appended to the signals' group at a time (asammdf keeps them in its own temporary file)"""


def _state(mdf, tr) -> None:
    """The rig's signals as one channel group, appended a block at a time."""
    from asammdf import Signal

    names = [k for k in tr.signals if k != "t"]
    t, units = tr["t"], tr.units
    head = slice(0, BLOCK)
    mdf.append([Signal(np.asarray(tr[k][head]), np.asarray(t[head]), name=k, unit=units[k]) for k in names],
               comment=TOPIC_STATE)  # fmt: skip
    for a in range(BLOCK, len(t), BLOCK):
        b = slice(a, a + BLOCK)
        mdf.extend(0, [(np.asarray(t[b]), None), *((np.asarray(tr[k][b]), None) for k in names)])


def write_mf4(rec: Recording, path: Path) -> None:
    from asammdf import MDF

    mdf = MDF(version=MDF_VERSION)
    try:
        _state(mdf, rec.trace)
        _table(mdf, rec.params, PARAM_FIELDS, TOPIC_PARAMS)
        _table(mdf, rec.events, EVENT_FIELDS, TOPIC_EVENTS)
        mdf.header.comment = header_comment(rec.metadata)
        mdf.save(path, overwrite=True)
    finally:
        mdf.close()
