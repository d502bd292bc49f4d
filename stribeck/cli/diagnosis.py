"""The gap diagnosis: ``diagnose`` (a recording, or a real data set through its adapter) and
``gap-benchmark`` (the diagnosis on stand-in recordings whose effect it is not told)."""

from __future__ import annotations

import json
from pathlib import Path

from stribeck.cli.common import emit
from stribeck.core.errors import StribeckError


def cmd_diagnose(args) -> None:
    if args.adapter == "emps":
        _diagnose_emps(args)
        return
    if args.adapter in ("hsm150", "rack-pinion"):
        _diagnose_folder(args)
        return
    if args.validate:
        raise StribeckError("--validate needs --adapter emps")
    from stribeck.core.diagnosis.data import load

    trace = load(args.file)  # before the heavy imports, so that a bad file is told at once
    from stribeck.core.diagnosis.pipeline import diagnose
    from stribeck.core.diagnosis.report import format_diagnosis

    with _progress(not args.json) as say:
        diagnosis = diagnose(trace, device=args.device, progress=say, keep_series=bool(args.report))
    doc, series = diagnosis.to_json(), diagnosis.series
    if args.report:
        from stribeck.core.diagnosis.report import write_report

        doc["report"] = str(write_report(doc, series, args.report))
    emit(args, doc, format_diagnosis(doc))


def _diagnose_emps(args) -> None:
    from stribeck.core.diagnosis.realdata import diagnose_emps
    from stribeck.core.diagnosis.report import format_diagnosis

    doc = diagnose_emps(args.file, args.validate)
    if args.report:
        from stribeck.core.diagnosis.report import write_report

        doc["report"] = str(write_report(doc, None, args.report))
    emit(args, doc, format_diagnosis(doc))


def _diagnose_folder(args) -> None:
    """The data sets whose FILE is a folder (hsm150, rack-pinion)."""
    from stribeck.core.diagnosis import realdata

    if args.validate:
        raise StribeckError("--validate goes with --adapter emps")
    fn = realdata.diagnose_hsm150 if args.adapter == "hsm150" else realdata.diagnose_rack_pinion
    doc = fn(args.file)
    text = _flat_text(doc)
    if args.report:  # no figures for these data sets yet: the result as JSON and as text
        folder = Path(args.report)
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "diagnosis.json").write_text(json.dumps(doc, indent=1, default=str))
        (folder / "diagnosis.txt").write_text(text + "\n")
        doc["report"] = str(folder / "diagnosis.txt")
        text += f"\nreport: {doc['report']}"
    emit(args, doc, text)


def _flat_text(doc, prefix: str = "") -> str:
    """A nested result as 'path: value' lines for reading (numbers to 4 significant digits)."""
    lines = []
    items = doc.items() if isinstance(doc, dict) else enumerate(doc)
    for k, v in items:
        key = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, dict) or (isinstance(v, list) and v and isinstance(v[0], dict)):
            lines.append(_flat_text(v, key))
        elif isinstance(v, float):
            lines.append(f"{key}: {v:.4g}")
        elif isinstance(v, list):
            lines.append(f"{key}: " + ", ".join(f"{x:.4g}" if isinstance(x, float) else str(x) for x in v))
        else:
            lines.append(f"{key}: {v}")
    return "\n".join(lines)


def _progress(show: bool):
    from contextlib import contextmanager

    from tqdm import tqdm

    @contextmanager
    def cm():
        with tqdm(total=100, disable=not show, desc="diagnose", bar_format="{l_bar}{bar}| {postfix}") as bar:

            def say(f, text):
                bar.n = round(100 * f)
                bar.set_postfix_str(text)

            yield say

    return cm()


def cmd_gap_benchmark(args) -> None:
    from stribeck.core.diagnosis.benchmark import format_benchmark, gap_benchmark

    if args.scheduler or args.workers:
        from stribeck.core.sweep.gap import gap_benchmark_dask

        d = gap_benchmark_dask(
            seed=args.seed,
            cases=args.cases,
            scheduler=args.scheduler,
            workers=args.workers,
            progress=not args.json,
            probe=args.probe,
            kinds=args.kinds,
        )
        emit(args, d, format_benchmark(d) + f"\nengine: {d['engine']['scheduler']}, {d['engine']['workers']} workers")
        return
    d = gap_benchmark(seed=args.seed, cases=args.cases, progress=not args.json, probe=args.probe, kinds=args.kinds)
    emit(args, d, format_benchmark(d))
