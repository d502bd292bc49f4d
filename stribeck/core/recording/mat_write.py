"""A recording as a MATLAB level-5 ``.mat`` (``scipy.io.savemat``): each signal a column vector
under its own name, ``units`` and ``metadata`` structs beside them, the parameter changes and
the events as structs of columns (``params.t``, ``params.name``, ...)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from stribeck.core.errors import DataError
from stribeck.core.recording.mcap_read import Recording
from stribeck.core.recording.mf4_write import EVENT_FIELDS, PARAM_FIELDS, as_text

LEVEL5_MAX_BYTES = 2**31 - 1
"""level 5 stores a variable's size in 32 bits: larger ones need v7.3 (HDF5), not written here"""


def _field(name: str) -> str:
    """A MATLAB identifier for ``name``."""
    f = re.sub(r"\W", "_", name)
    return f if re.match(r"[A-Za-z]", f) else f"x{f}"


def _struct(d: dict) -> dict:
    """Metadata as MATLAB holds it: nested dicts as structs, numbers and text as they are, the
    rest (lists, None, booleans) as JSON text."""
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out[_field(k)] = _struct(v)
        elif isinstance(v, str) or (isinstance(v, int | float) and not isinstance(v, bool)):
            out[_field(k)] = v
        else:
            out[_field(k)] = json.dumps(v)
    return out


def _columns(rows: list[dict], fields: tuple[str, ...]) -> dict:
    cols = {"t": np.array([float(r["t"]) for r in rows]).reshape(-1, 1)}
    for k in fields:
        cells = np.empty((len(rows), 1), dtype=object)
        cells[:, 0] = [as_text(r.get(k)) for r in rows]
        cols[k] = cells
    return cols


def write_mat(rec: Recording, path: Path) -> None:
    from scipy.io import savemat

    tr = rec.trace
    big = max((v.nbytes for v in tr.signals.values()), default=0)
    if big > LEVEL5_MAX_BYTES:
        raise DataError(
            f"a signal of {big / 2**20:.0f} MiB is over the .mat level 5 limit of 2 GiB a variable: export as mf4"
        )
    doc = {_field(k): np.asarray(v, dtype=float).reshape(-1, 1) for k, v in tr.signals.items()}
    doc["units"] = {_field(k): u for k, u in tr.units.items()}
    doc["metadata"] = _struct(rec.metadata)
    doc["params"] = _columns(rec.params, PARAM_FIELDS)
    doc["events"] = _columns(rec.events, EVENT_FIELDS)
    savemat(path, doc, long_field_names=True, do_compression=True, oned_as="column")
