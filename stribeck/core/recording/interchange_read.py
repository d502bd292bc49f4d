"""MF4 and MAT files read as the interchange signals (``t, u, omega`` and, where present,
``theta, x, i, omega_ref``), for the diagnosis and uploads: a channel or variable of each name
(any case; the MF4's time master or a ``time`` as ``t``), with the source and protocol where the
file's metadata carries stribeck's. A file that is not one, or lacks a signal, is a DataError
that names what is missing."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from stribeck.core.errors import DataError
from stribeck.core.trace import Trace

REQUIRED = ("u", "omega")
OPTIONAL = ("theta", "x", "i", "omega_ref")
META_PREFIX = "stribeck.recording."
"""the MF4 header's common properties that carry a recording's metadata (mf4_write.header_comment)"""


def _pick(names, want: str) -> str | None:
    by_lower = {n.lower(): n for n in names}
    return by_lower.get(want)


def _trace(t: np.ndarray, get, names, meta: dict, path: Path) -> Trace:
    missing = [k for k in REQUIRED if _pick(names, k) is None]
    if missing:
        raise DataError(f"{path.name}: no {' or '.join(missing)} signal (it needs t, u and omega)")
    cols = {"t": np.asarray(t, dtype=float).ravel()}
    for k in (*REQUIRED, *OPTIONAL):
        name = _pick(names, k)
        if name is not None:
            v = np.asarray(get(name), dtype=float).ravel()
            if v.shape != cols["t"].shape:
                raise DataError(f"{path.name}: {name} has {v.size} samples where t has {cols['t'].size}")
            cols[k] = v
    return Trace(cols, meta)


def _mf4_meta(comment: str) -> dict:
    """The source and protocol among the header's common properties (none in a plain comment)."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.fromstring(comment or "")
    except ET.ParseError:
        return {}
    props = {e.get("name"): e.text for e in root.iter("e")}
    return {k: props[META_PREFIX + k] for k in ("source", "protocol") if props.get(META_PREFIX + k)}


def read_mf4(path: Path) -> Trace:
    from asammdf import MDF

    try:
        mdf = MDF(path)
    except Exception as exc:  # asammdf raises many kinds for a foreign or cut file
        raise DataError(f"{path.name} is not a readable MF4 file: {exc}") from None
    try:
        u = _pick(mdf.channels_db, "u")
        if u is None:
            raise DataError(f"{path.name}: no u signal (it needs t, u and omega)")
        group = mdf.channels_db[u][0][0]
        names = [c.name for c in mdf.groups[group].channels]
        t = mdf.get(u, group=group).timestamps
        return _trace(t, lambda n: mdf.get(n, group=group).samples, names, _mf4_meta(mdf.header.comment), path)
    finally:
        mdf.close()


def read_mat(path: Path) -> Trace:
    from scipy.io import loadmat

    try:
        m = loadmat(path, simplify_cells=True)
    except Exception as exc:  # scipy raises several kinds for a foreign or cut file
        raise DataError(f"{path.name} is not a readable MAT file (level 5): {exc}") from None
    names = [k for k, v in m.items() if not k.startswith("__") and isinstance(v, np.ndarray)]
    t = _pick(names, "t") or _pick(names, "time")
    if t is None:
        raise DataError(f"{path.name}: no t signal (it needs t, u and omega)")
    meta = (m.get("metadata") or {}).get("stribeck_recording") or {}
    meta = {
        k: meta[k]
        for k in ("source", "protocol")
        if isinstance(meta, dict) and isinstance(meta.get(k), str) and meta[k]
    }
    return _trace(m[t], lambda n: m[n], names, meta, path)
