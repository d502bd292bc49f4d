"""Recordings: ``record`` (a protocol run headless, written as the rig's logger writes it) and
``trace`` (what an MCAP recording holds, or the recording as the interchange CSV)."""

from __future__ import annotations

from pathlib import Path

from stribeck.cli.common import emit, standin
from stribeck.core.errors import StribeckError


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
    from stribeck.core.recording.csv_io import write_csv
    from stribeck.core.recording.mcap_read import csv_meta, info, read_recording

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
    if not args.csv:
        raise StribeckError("trace export needs --csv (the one export format so far)")
    rec = read_recording(args.file)
    out = Path(args.out) if args.out else Path(args.file).with_suffix(".csv")
    write_csv(rec.trace, out, csv_meta(rec))
    emit(args, {"csv": str(out), "samples": len(rec.trace)}, f"wrote {len(rec.trace)} samples to {out}")
