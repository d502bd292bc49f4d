"""Exported recordings read back by readers other than the writers: mdfreader for MF4 (asammdf
writes them), scipy's loadmat for MAT, each checked against the MCAP's own reading."""

from __future__ import annotations

import json

import numpy as np

from stribeck.core.names import SIGNAL_UNITS
from stribeck.core.recording.mcap_read import Recording


def check_mf4(path, rec: Recording) -> None:
    """Every sample, its unit and the time master [s]; the parameter changes; the metadata."""
    import mdfreader
    from mdfreader.mdfinfo4 import Info4

    m = mdfreader.Mdf(str(path))
    tr = rec.trace
    master = m.get_channel_master("u")
    assert m.get_channel_unit(master) == "s"
    assert np.array_equal(m.get_channel_data(master), tr["t"])
    for k in tr.signals:
        if k != "t":
            assert np.array_equal(m.get_channel_data(k), tr[k]), k
            assert m.get_channel_unit(k) == SIGNAL_UNITS[k], k
            assert m.get_channel_master(k) == master, k
    if rec.params:
        names = m.get_channel_data("params.name")
        assert [str(n) for n in names] == [p["name"] for p in rec.params]
        new = [json.loads(v) for v in m.get_channel_data("params.new")]
        assert new == [p["new"] for p in rec.params]
        times = m.get_channel_data(m.get_channel_master("params.name"))
        assert np.array_equal(times, [p["t"] for p in rec.params])
    header = Info4(str(path))["HD"]["Comment"]
    for record, fields in rec.metadata.items():
        for key, value in fields.items():
            got = header[f"{record}.{key}"]
            # an empty text element reads as None
            assert ((got or "") if isinstance(value, str) else json.loads(got)) == value, (record, key, got)


def check_mat(path, rec: Recording) -> None:
    """Every signal a column vector under its name, units and metadata structs, the parameter changes."""
    from scipy.io import loadmat

    m = loadmat(str(path), simplify_cells=False)
    tr = rec.trace
    for k in tr.signals:
        assert m[k].shape == (len(tr), 1), k
        assert np.array_equal(m[k][:, 0], tr[k]), k
        assert str(m["units"][k][0, 0][0]) == SIGNAL_UNITS[k], k
    flat = loadmat(str(path), simplify_cells=True)
    meta = flat["metadata"]["stribeck_recording"]
    assert meta["source"] == rec.metadata["stribeck.recording"]["source"]
    if rec.params:
        p = flat["params"]
        names = [p["name"]] if isinstance(p["name"], str) else list(p["name"])
        assert names == [x["name"] for x in rec.params]
        assert np.allclose(np.atleast_1d(p["t"]), [x["t"] for x in rec.params])
