"""What the recordings viewer shows, computed apart from any UI (the panel runs it in a
worker process, so reading a large recording never takes the loop's interpreter time):
one or two recordings aligned in time, and the RMS error of each tracking cycle.

Alignment: at the capture's trigger, except for an immediate trigger (or none), whose
instant says nothing about the motion: there the first rising zero crossing of omega_ref
(phase 0 of a sine reference, where the loop starts its cycles) is used, so two captures
of the same reference overlay in phase.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from stribeck.core.experiments.track import cycle_rms_from
from stribeck.core.recording.mcap_read import read_recording
from stribeck.core.recording.names import METADATA_RECORDING
from stribeck.core.reference import PAPER_REFERENCE

VIEW_POINTS = 4000
"""the viewer's common time grid holds at most this many points"""


def reference_period_s(reference: dict | None) -> float | None:
    """The period [s] of a recorded reference (``settings_doc`` form), None if not periodic."""
    kind = (reference or {}).get("kind")
    if kind == "paper":
        return PAPER_REFERENCE.period_s
    if kind == "sine" and reference.get("frequency_rad_s"):
        return 2 * math.pi / float(reference["frequency_rad_s"])
    return None


def rising_zero_crossing(t_s: np.ndarray, v: np.ndarray) -> float | None:
    """Time [s] of the first upward zero crossing of ``v`` (linearly interpolated)."""
    k = np.flatnonzero((v[:-1] < 0) & (v[1:] >= 0))
    if not k.size:
        return None
    i = int(k[0])
    return float(t_s[i] - v[i] * (t_s[i + 1] - t_s[i]) / (v[i + 1] - v[i]))


def _one(path: Path) -> dict:
    rec = read_recording(path)
    tr = rec.trace
    meta = rec.metadata.get(METADATA_RECORDING, {})
    trigger_kind = ((meta.get("capture") or {}).get("trigger") or {}).get("kind", "immediate")
    t = tr["t"]
    has_ref = "omega" in tr.signals and "omega_ref" in tr.signals
    period = reference_period_s(meta.get("reference"))
    zero = rising_zero_crossing(t, tr["omega_ref"]) if "omega_ref" in tr.signals and period else None
    trig = next((ev["t"] for ev in rec.events if ev["kind"] == "trigger"), float(t[0]))
    if trigger_kind == "immediate" and zero is not None:
        t0, aligned = zero, "on the reference's phase (immediate trigger)"
    else:
        t0, aligned = trig, f"at the trigger ({trigger_kind})"
    sig = tr["omega"] if "omega" in tr.signals else next(v for k, v in tr.signals.items() if k != "t")
    label = "omega" if "omega" in tr.signals else next(k for k in tr.signals if k != "t")
    out = {"name": path.name, "t": t - t0, "signal": sig, "label": label, "aligned": aligned, "rms": None}
    if not has_ref:
        missing = [s for s in ("omega", "omega_ref") if s not in tr.signals]
        out["why"] = f"no {' and '.join(missing)} in this recording: capture both for the RMS per cycle"
    elif period is None:
        out["why"] = f"the reference ({(meta.get('reference') or {}).get('kind', 'unknown')}) has no cycles"
    else:
        start = zero if zero is not None else float(t[0])
        rms = cycle_rms_from(t, tr["omega_ref"] - tr["omega"], period, start)
        out["rms"] = [float(x) for x in rms]
        out["why"] = None if rms.size else f"shorter than one cycle of {period:.3f} s"
    return out


def view(paths: list[Path]) -> dict:
    """The viewer's data for one or two recordings: a common grid ``t`` [s] from the
    alignment point, each recording's signal on it (NaN outside it), and per recording its
    name, signal label, how it was aligned, RMS per cycle [rps] or why there is none.
    Raises DataError for a file that is not a readable recording."""
    rows = [_one(Path(p)) for p in paths]
    grid = np.unique(np.concatenate([r["t"] for r in rows]))
    if grid.size > VIEW_POINTS:
        grid = np.linspace(grid[0], grid[-1], VIEW_POINTS)
    series = [np.interp(grid, r["t"], r["signal"], left=np.nan, right=np.nan) for r in rows]
    return {
        "t": grid,
        "series": series,
        "rows": [{k: v for k, v in r.items() if k not in ("t", "signal")} for r in rows],
    }
