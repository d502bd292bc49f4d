"""What ``stribeck sweep`` prints: the run's summary and the dataset's best point."""

from __future__ import annotations

import math

from stribeck.core.sweep.spec import SweepSpec
from stribeck.core.sweep.store import read_dataset

SCORE = {"track": "mean_rms_rps", "identify-train-track": "mean_rms_rps", "diagnose": "correct"}


def dataset_summary(spec: SweepSpec, out: str) -> dict:
    """Rows, failures and trips in the dataset, and (for tracking tasks) the best point:
    the lowest mean RMS [rps] among the points that neither failed nor tripped."""
    t = read_dataset(out)
    rows = t.to_pylist()
    doc = {"rows": len(rows), "failed_rows": sum(r["error"] is not None for r in rows)}
    doc["unique_points"] = len({r["point"] for r in rows})
    if spec.task == "diagnose":
        ok = [r for r in rows if r["error"] is None]
        doc["top1_correct"] = sum(bool(r["correct"]) for r in ok)
        doc["scored"] = len(ok)
        return doc
    doc["trips"] = sum(r["trip"] is not None for r in rows)
    ok = [r for r in rows if r["error"] is None and r["trip"] is None and math.isfinite(r["mean_rms_rps"] or math.nan)]
    if ok:
        best = min(ok, key=lambda r: r["mean_rms_rps"])
        doc["best"] = {"point": best["point"], **{p: best[p] for p in spec.paths}, "mean_rms_rps": best["mean_rms_rps"]}
    return doc


def format_sweep(d: dict) -> str:
    lines = [
        f"{d['spec']} ({d['task']}, spec {d['spec_hash']}): {d['points']} points, {d['to_run']} to run "
        f"({d['already_done']} already in {d['out']})",
        f"  engine {d['engine']}, {d['workers']} workers, {d['tasks']} tasks of up to {d['batch_points']} points",
        f"  {d['written']} rows written, {d['failed']} failed, in {d['wall_s']:.1f} s",
    ]
    ds = d.get("dataset", {})
    if ds:
        extra = f", {ds['trips']} tripped" if "trips" in ds else ""
        lines.append(f"  dataset: {ds['rows']} rows, {ds['unique_points']} points, {ds['failed_rows']} failed{extra}")
        if "best" in ds:
            b = ds["best"]
            params = ", ".join(f"{k} {v:g}" if isinstance(v, float) else f"{k} {v}" for k, v in b.items())
            lines.append(f"  best: {params}")
        if "top1_correct" in ds:
            lines.append(f"  top effect correct in {ds['top1_correct']} of {ds['scored']}")
    return "\n".join(lines)
