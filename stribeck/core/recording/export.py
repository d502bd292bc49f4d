"""A recording in the formats engineers' tools read (``stribeck trace export``, the API's
``?format=`` and the Trace tab's buttons): the interchange CSV, ASAM MDF 4 and MATLAB's .mat.
A file is written under a hidden name beside its own and renamed into place once whole, so no
half-written one is ever there to be served or opened."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

from stribeck.core.names import EXPORT_FORMATS
from stribeck.core.recording.csv_io import write_csv
from stribeck.core.recording.mat_write import write_mat
from stribeck.core.recording.mcap_read import Recording, csv_meta, read_recording
from stribeck.core.recording.mf4_write import write_mf4

MEDIA_TYPES = {"csv": "text/csv", "mf4": "application/octet-stream", "mat": "application/x-matlab-data"}


def _write_csv(rec: Recording, path: Path) -> None:
    write_csv(rec.trace, path, csv_meta(rec))


WRITERS = {"csv": _write_csv, "mf4": write_mf4, "mat": write_mat}


def export_recording(src: Path, out: Path, fmt: str) -> int:
    """The MCAP recording ``src`` written to ``out`` as ``fmt``; its samples. DataError if it
    does not read."""
    if fmt not in WRITERS:
        raise ValueError(f"unknown export format {fmt!r}: one of {', '.join(EXPORT_FORMATS)}")
    # the format's own suffix last: asammdf and savemat would otherwise append theirs
    part = out.with_name(f".{out.name}.part.{fmt}")
    with tempfile.TemporaryDirectory(prefix="stribeck-spill-") as spill:
        rec = read_recording(Path(src), spill_to=Path(spill))  # the signals on disk, not in memory
        try:
            WRITERS[fmt](rec, part)
            os.replace(part, out)
        finally:
            with contextlib.suppress(FileNotFoundError):
                part.unlink()
        n = len(rec.trace)
        del rec  # the memory maps, before their files go
    return n


def export_bytes(src: Path, fmt: str) -> bytes:
    """The recording ``src`` as the bytes of a ``fmt`` file."""
    with tempfile.TemporaryDirectory(prefix="stribeck-export-") as d:
        out = Path(d) / f"recording.{fmt}"
        export_recording(src, out, fmt)
        return out.read_bytes()
