"""The recordings viewer's numbers: immediate captures of the same run overlay in phase, the
RMS per cycle matches the tracking experiment's, a recording without the signals says why."""

import numpy as np
import pytest

from stribeck.core.experiments.track import track
from stribeck.core.recording.mcap_write import TraceWriter
from stribeck.core.recording.view import view
from stribeck.core.reference import PAPER_REFERENCE


def _write(path, tr, signals, start_s, length_s, trigger="immediate", reference=None):
    sel = (tr["t"] >= start_s) & (tr["t"] < start_s + length_s)
    meta = {"reference": reference or {"kind": "paper"}, "capture": {"trigger": {"kind": trigger}}}
    w = TraceWriter(path, signals, meta)
    t_ns = np.round(tr["t"][sel] * 1e9).astype(np.int64)
    w.write_samples(t_ns, {s: tr[s][sel] for s in signals})
    w.write_event(int(t_ns[0]), "trigger")
    w.finish()
    return path


@pytest.fixture(scope="module")
def run():
    return track("nfl", cycles=6)


def test_immediate_captures_overlay_in_phase_and_score_their_cycles(tmp_path, run):
    tr = run.trace
    period = PAPER_REFERENCE.period_s
    # two captures started at unrelated instants of the same run
    a = _write(tmp_path / "a.mcap", tr, ["omega", "omega_ref"], 0.3 * period, 3.2 * period)
    b = _write(tmp_path / "b.mcap", tr, ["omega", "omega_ref"], 1.75 * period, 3.2 * period)
    v = view([a, b])
    sa, sb = v["series"]
    both = np.isfinite(sa) & np.isfinite(sb)
    assert both.sum() > 1000
    assert np.abs(sa[both] - sb[both]).max() < 0.05 * 12  # the same phase of the same motion
    assert abs(v["t"][np.flatnonzero(both)[0]]) < period  # from the first phase-0 instant on
    rows = v["rows"]
    assert all("reference's phase" in r["aligned"] for r in rows)
    # full cycles only, each the experiment's own figure for that cycle
    assert len(rows[0]["rms"]) == 2 and len(rows[1]["rms"]) == 2
    np.testing.assert_allclose(rows[0]["rms"], run.cycle_rms_rps[1:3], rtol=2e-3)
    np.testing.assert_allclose(rows[1]["rms"], run.cycle_rms_rps[2:4], rtol=2e-3)


def test_a_recording_without_the_signals_says_why(tmp_path, run):
    c = _write(tmp_path / "c.mcap", run.trace, ["u", "x"], 0.0, 1.0, trigger="level")
    d = _write(tmp_path / "d.mcap", run.trace, ["omega", "omega_ref"], 0.0, 1.0, reference={"kind": "constant"})
    rc, rd = view([c, d])["rows"]
    assert rc["rms"] is None and "no omega and omega_ref" in rc["why"]
    assert "at the trigger (level)" in rc["aligned"]
    assert rd["rms"] is None and "constant" in rd["why"]
