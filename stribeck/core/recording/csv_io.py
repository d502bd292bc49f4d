"""The interchange CSV of ``shared/RIG.md``: ``# key: value`` metadata lines, a header row,
columns t [s], u [A], omega [rps], theta [rev], x [m], i [A], omega_ref [rps] (extra columns
kept)."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np

from stribeck.core.errors import DataError
from stribeck.core.trace import Trace

COLUMNS = ("t", "u", "omega", "theta", "x", "i", "omega_ref")
ROWS_AT_ONCE = 65_536
"""rows formatted at a time by :func:`write_csv`"""


def write_csv(trace: Trace, out, meta: dict | None = None) -> None:
    """Write ``trace`` to a path or text stream; the RIG.md columns first, then the others."""
    cols = [c for c in COLUMNS if c in trace.signals] + [c for c in trace.signals if c not in COLUMNS]
    own = isinstance(out, (str, Path))
    f = open(out, "w", newline="") if own else out  # noqa: SIM115
    try:
        for k, v in (meta or {}).items():
            f.write(f"# {k}: {v if isinstance(v, str) else json.dumps(v)}\n")
        f.write(",".join(cols) + "\n")
        for a in range(0, len(trace), ROWS_AT_ONCE):  # a block at a time: a long recording stays on disk
            data = np.column_stack([trace[c][a : a + ROWS_AT_ONCE] for c in cols])
            np.savetxt(f, data, delimiter=",", fmt="%.10g")
    finally:
        if own:
            f.close()


def read_csv(path) -> Trace:
    """Read an interchange CSV; metadata lines go to ``trace.meta``."""
    try:
        text = Path(path).read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"cannot read CSV {path}: {exc}") from None
    meta, lines = {}, text.splitlines()
    i = 0
    while i < len(lines) and lines[i].startswith("#"):
        key, _, value = lines[i][1:].partition(":")
        meta[key.strip()] = value.strip()
        i += 1
    if i >= len(lines):
        raise DataError(f"{path}: no header row")
    header = next(csv.reader([lines[i]]))
    if "t" not in header:
        raise DataError(f"{path}: the header has no 't' column")
    rows = [ln for ln in lines[i + 1 :] if ln.strip()]
    if not rows:
        raise DataError(f"{path}: no data rows after the header")
    try:
        data = np.loadtxt(io.StringIO("\n".join(rows)), delimiter=",", ndmin=2)
    except ValueError as exc:
        raise DataError(f"{path}: malformed data rows: {exc}") from None
    if data.shape[1] != len(header):
        raise DataError(f"{path}: {data.shape[1]} values per row for {len(header)} columns")
    return Trace({h: data[:, j] for j, h in enumerate(header)}, meta)
