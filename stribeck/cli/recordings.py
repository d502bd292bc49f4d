"""Recordings: ``record`` (a protocol run headless, written as the rig's logger writes it) and
``trace`` (what an MCAP recording holds, or the recording as CSV, MF4 or MAT)."""

from __future__ import annotations

from pathlib import Path

from stribeck.cli.common import emit, standin
from stribeck.core.errors import StribeckError
from stribeck.core.names import EXPORT_FORMATS


def cmd_record(args) -> None:
    from stribeck.core.recording.record import record, write_recording

    if not args.out:
        raise StribeckError("--out FILE.csv|FILE.mcap is required")
    if not args.out.lower().endswith((".csv", ".mcap")):
        raise StribeckError(f"--out must end in .csv or .mcap, got {args.out!r}")
    sd = standin(args)
    tr = record(args.protocol, sd, seed=args.seed, rate_hz=args.rate, label=args.label, progress=not args.json)
    path = write_recording(tr, args.out)
    doc = {"out": str(path), "samples": len(tr), "duration_s": float(tr["t"][-1] - tr["t"][0]), **tr.meta}
    emit(
        args,
        doc,
        f"wrote {path}: {len(tr)} samples at {args.rate:g} Hz, protocol {args.protocol}, "
        f"rig {args.rig}{' (' + sd.name + ')' if sd else ''}",
    )


def cmd_trace(args) -> None:
    from stribeck.core.recording.export import export_recording
    from stribeck.core.recording.mcap_read import info

    if args.action == "info":
        d = info(args.file)
        d.pop("metadata")
        lines = [
            f"{d['name']}: {d['samples']} samples, {d['duration_s']:.4f} s ({d['start_s']:.4f} .. {d['end_s']:.4f} s)"
            f", {d['size_bytes']} bytes, library {d['library']}"
            + (", RECOVERED after a crash" if d["recovered"] else "")
        ]
        lines += [f"  {t['topic']:12} {t['schema'] or '-':24} {t['messages']:>9} messages" for t in d["topics"]]
        emit(args, d, "\n".join(lines))
        return
    fmt = "csv" if args.csv else args.format
    if fmt is None:
        raise StribeckError(f"trace export needs --format ({', '.join(EXPORT_FORMATS)})")
    out = Path(args.out) if args.out else Path(args.file).with_suffix(f".{fmt}")
    n = export_recording(Path(args.file), out, fmt)
    emit(args, {fmt: str(out), "format": fmt, "samples": n}, f"wrote {n} samples to {out}")
