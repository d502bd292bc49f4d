"""The ``stribeck`` command line. Every subcommand takes ``--json`` and then prints one JSON
object on stdout; errors are one line on stderr and exit status 2."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from stribeck.core.errors import StribeckError
from stribeck.core.names import PROTOCOLS
from stribeck.core.numba_cache import use_numba_cache_dir


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, no usage dump
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def _weights(spec: str):
    from stribeck.core.network.model import PAPER_WEIGHTS, load_weights

    if spec == "paper":
        return PAPER_WEIGHTS
    if spec == "trained":
        from stribeck.core.experiments.identify import identify
        from stribeck.core.experiments.train import train

        return train(identify(), baselines=False).lm.weights
    return load_weights(spec)


def _emit(args, doc: dict, text: str) -> None:
    print(json.dumps(doc) if args.json else text)


def cmd_identify(args) -> None:
    from stribeck.core.experiments.identify import identify

    r = identify()
    doc = r.to_json()
    if args.out:
        Path(args.out).write_text(json.dumps(doc, indent=1))
    _emit(
        args,
        doc,
        f"{r.pairs} pairs over {r.duration_s:.1f} s simulated, max |x| {r.max_abs_x_m:.3f} m, "
        f"breakaway {r.stiction_current_A[0]:.4f} / {r.stiction_current_A[1]:.4f} A"
        + (f"; written to {args.out}" if args.out else ""),
    )


def _load_identification(path: str):
    import numpy as np

    from stribeck.core.errors import DataError
    from stribeck.core.network.lm import TrainingData

    try:
        doc = json.loads(Path(path).read_text())
        w = np.concatenate([np.asarray(doc["omega_rps"], float), np.asarray(doc.get("stiction_omega_rps", []), float)])
        i = np.concatenate([np.asarray(doc["current_A"], float), np.asarray(doc.get("stiction_current_A", []), float)])
    except OSError as exc:
        raise DataError(f"cannot read identification file {path}: {exc.strerror}") from None
    except (ValueError, KeyError, TypeError) as exc:
        raise DataError(f"identification file {path} is malformed (need omega_rps and current_A): {exc}") from None
    return TrainingData(w, i)


def cmd_train(args) -> None:
    from stribeck.core.experiments.identify import identify
    from stribeck.core.experiments.train import train

    data = _load_identification(args.data) if args.data else identify()
    t = train(data, baselines=not args.no_baselines, progress=not args.json)
    doc = t.to_json()
    if args.out:
        from stribeck.core.network.model import weights_to_json

        Path(args.out).write_text(json.dumps(weights_to_json(t.lm.weights), indent=1))
    W1, W2 = doc["W1"], doc["W2"]
    _emit(
        args,
        doc,
        f"LM: {doc['epochs']} epochs to within 1 % of final SSE {doc['final_sse']:.3e} A^2 "
        f"({doc['epochs_run']} run: {doc['stop_reason']})\nW1 = {W1}\nW2 = {W2}",
    )


def cmd_track(args) -> None:
    from dataclasses import replace

    from stribeck.core.experiments.track import track
    from stribeck.core.params import GAIN_SETS

    gains = GAIN_SETS[args.gains][args.controller]
    overrides = {k: getattr(args, k) for k in ("kp", "ki", "kd", "kv", "n") if getattr(args, k) is not None}
    try:
        gains = replace(gains, **overrides)
    except TypeError:
        raise StribeckError(f"gains {sorted(overrides)} do not all belong to controller {args.controller}") from None
    sd = _standin(args)
    r = track(args.controller, gains, _weights(args.weights), cycles=args.cycles, standin=sd)
    doc = {
        "rig": args.rig if sd is None else sd.name,
        "controller": args.controller,
        "gains": args.gains,
        "weights": args.weights,
        "mean_rms_rps": r.mean_rms_rps,
        "cycle_rms_rps": r.cycle_rms_rps.tolist(),
        "cycles": args.cycles,
    }
    _emit(
        args,
        doc,
        f"{args.controller} ({args.gains} gains, rig {doc['rig']}): mean RMS {r.mean_rms_rps:.3f} rps "
        f"over {args.cycles} cycles",
    )


def cmd_compare(args) -> None:
    from tqdm import tqdm

    from stribeck.core.experiments.compare import ROWS, check, compare, figures, format_compare

    if args.seed is None:
        args.seed = 0  # a compare is one unit, the same in every run
    rows = tuple(r.strip() for r in args.rows.split(",")) if args.rows else ROWS
    check(args.task, args.gains, rows)
    sd = _standin(args)
    with tqdm(total=len(rows), disable=args.json, desc="compare", unit="row") as bar:
        started = []

        def say(label):
            bar.update(1 if started else 0)  # the row before is done
            started.append(label)
            bar.set_postfix_str(label + (" (record a gap probe, diagnose it)" if label == "nfl_informed" else ""))

        doc, results = compare(
            sd, args.task, args.gains, args.cycles, rows, seed=args.seed, progress=say, outer=args.outer
        )
        bar.update(bar.total - bar.n)
    text = format_compare(doc)
    if args.out:
        doc["figures"] = [str(p) for p in figures(args.out, doc, results)]
        text += "\nfigures: " + ", ".join(doc["figures"])
    _emit(args, doc, text)


def cmd_table1(args) -> None:
    from stribeck.core.experiments.table1 import format_table1, table1

    t = table1(baselines=not args.no_baselines, progress=not args.json)
    doc = t.to_json()
    if args.plot:
        from stribeck.core import plots
        from stribeck.core.network.model import PAPER_WEIGHTS

        d = Path(args.plot)
        d.mkdir(parents=True, exist_ok=True)
        files = [
            plots.friction_curve(d / "fig5_friction_curve.png", t.identification, t.training.lm.weights, PAPER_WEIGHTS)
        ]
        for gs in ("sim", "exp"):
            files.append(
                plots.tracking(
                    d / f"fig10_tracking_{gs}.png",
                    t.runs[gs]["pid"],
                    t.runs[gs]["nfl"],
                    f"PID vs NFL (trained network), {gs} gains",
                )
            )
        doc["plots"] = [str(f) for f in files]
    _emit(args, doc, format_table1(doc) + ("\nplots: " + ", ".join(doc["plots"]) if args.plot else ""))


def _standin(args):
    """The rig chosen by --rig/--scenario/--effect/--seed (None for the nominal rig)."""
    from stribeck.core.standin import parse_effect
    from stribeck.core.standin.scenarios import build_standin

    if args.rig == "nominal":
        if args.scenario or args.effect:
            raise StribeckError("--scenario and --effect need --rig standin")
        return None
    effects = tuple(parse_effect(e) for e in args.effect or ())
    return build_standin(args.scenario, effects, seed=args.seed, spread=not getattr(args, "no_spread", False))


def cmd_bench(args) -> None:
    from stribeck.bench.loop import bench, bench_standin, format_bench, format_bench_standin

    if args.rig == "standin":
        if not args.scenario and not args.effect:
            args.scenario = "lab-rig"
        d = bench_standin(_standin(args), repeats=2 if args.quick else 5)
        _emit(args, d, format_bench_standin(d))
        return
    d = bench(quick=args.quick)
    _emit(args, d, format_bench(d))


def cmd_record(args) -> None:
    from stribeck.core.recording.record import record, write_recording

    if not args.out:
        raise StribeckError("--out FILE.csv|FILE.mcap is required")
    if not args.out.lower().endswith((".csv", ".mcap")):
        raise StribeckError(f"--out must end in .csv or .mcap, got {args.out!r}")
    sd = _standin(args)
    tr = record(args.protocol, sd, seed=args.seed, rate_hz=args.rate, label=args.label, progress=not args.json)
    path = write_recording(tr, args.out)
    doc = {"out": str(path), "samples": len(tr), "duration_s": float(tr["t"][-1] - tr["t"][0]), **tr.meta}
    _emit(
        args,
        doc,
        f"wrote {path}: {len(tr)} samples at {args.rate:g} Hz, protocol {args.protocol}, "
        f"rig {args.rig}{' (' + sd.name + ')' if sd else ''}",
    )


def cmd_trace(args) -> None:
    from stribeck.core.recording.csv_io import write_csv
    from stribeck.core.recording.mcap_io import csv_meta, info, read_recording

    if args.action == "info":
        d = info(args.file)
        d.pop("metadata")
        lines = [
            f"{d['name']}: {d['samples']} samples, {d['duration_s']:.4f} s ({d['start_s']:.4f} .. {d['end_s']:.4f} s)"
            f", {d['size_bytes']} bytes, library {d['library']}"
            + (", RECOVERED after a crash" if d["recovered"] else "")
        ]
        lines += [f"  {t['topic']:12} {t['schema'] or '-':24} {t['messages']:>9} messages" for t in d["topics"]]
        _emit(args, d, "\n".join(lines))
        return
    if not args.csv:
        raise StribeckError("trace export needs --csv (the one export format so far)")
    rec = read_recording(args.file)
    out = Path(args.out) if args.out else Path(args.file).with_suffix(".csv")
    write_csv(rec.trace, out, csv_meta(rec))
    _emit(args, {"csv": str(out), "samples": len(rec.trace)}, f"wrote {len(rec.trace)} samples to {out}")


def cmd_bench_capture(args) -> None:
    from stribeck.bench.capture import bench_capture, format_bench_capture

    d = bench_capture(duration_s=args.duration)
    _emit(args, d, format_bench_capture(d))


def cmd_bench_server(args) -> None:
    from stribeck.bench.server import bench_server, format_bench_server

    d = bench_server(seconds=args.seconds)
    text = format_bench_server(d)
    if args.browsers:
        from stribeck.bench.panel import bench_panel, format_bench_panel

        d["panel"] = bench_panel(n_browsers=args.browsers, seconds=args.seconds)
        text += "\n" + format_bench_panel(d["panel"])
    _emit(args, d, text)


def cmd_soak(args) -> None:
    from stribeck.bench.soak import format_soak, soak

    say = (lambda line: None) if args.json else (lambda line: print(line, flush=True))
    d = soak(
        minutes=args.minutes, seed=args.seed, browser=not args.no_browser, progress=say, trace_memory=args.trace_memory
    )
    _emit(args, d, format_soak(d))


def cmd_diagnose(args) -> None:
    from stribeck.core.diagnosis.data import load
    from stribeck.core.diagnosis.report import format_diagnosis

    if args.adapter == "emps":
        from stribeck.core.diagnosis.realdata import diagnose_emps

        doc = diagnose_emps(args.file, args.validate)
        if args.report:
            from stribeck.core.diagnosis.report import write_report

            doc["report"] = str(write_report(doc, None, args.report))
        _emit(args, doc, format_diagnosis(doc))
        return
    if args.adapter in ("hsm150", "rack-pinion"):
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
        _emit(args, doc, text)
        return
    if args.validate:
        raise StribeckError("--validate needs --adapter emps")
    from stribeck.core.diagnosis.pipeline import diagnose

    with _progress(not args.json) as say:
        doc = diagnose(load(args.file), device=args.device, progress=say, keep_series=bool(args.report))
    series = doc.pop("_series", None)
    if args.report:
        from stribeck.core.diagnosis.report import write_report

        doc["report"] = str(write_report(doc, series, args.report))
    _emit(args, doc, format_diagnosis(doc))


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
        )
        _emit(args, d, format_benchmark(d) + f"\nengine: {d['engine']['scheduler']}, {d['engine']['workers']} workers")
        return
    d = gap_benchmark(seed=args.seed, cases=args.cases, progress=not args.json, probe=args.probe)
    _emit(args, d, format_benchmark(d))


def cmd_sweep(args) -> None:
    from stribeck.core.sweep.spec import example_text, load_spec

    if args.example:
        if args.spec:
            raise StribeckError("give a SPEC.toml or --example NAME, not both")
        text = example_text(args.example)
        _emit(args, {"example": args.example, "spec": text}, text.rstrip("\n"))
        return
    if not args.spec:
        raise StribeckError("give a SPEC.toml (or --example NAME to print an example spec)")
    from stribeck.core.sweep.engine import run_sweep
    from stribeck.core.sweep.report import dataset_summary, format_sweep

    spec = load_spec(args.spec)
    out = args.out or f"{spec.name}.parquet"
    d = run_sweep(
        spec, out, scheduler=args.scheduler, workers=args.workers, resume=args.resume, progress=not args.json,
        batch_points=args.batch,
    )  # fmt: skip
    d["dataset"] = dataset_summary(spec, out)
    _emit(args, d, format_sweep(d))


def cmd_sweep_plot(args) -> None:
    from stribeck.core.sweep.plot import sweep_plot

    d = sweep_plot(args.dataset, args.x, args.y, args.value, args.out)
    _emit(args, d, f"wrote {d['out']}: {d['value']} from {d['rows']} rows")


def cmd_bench_sweep(args) -> None:
    from stribeck.bench.sweep import bench_sweep, format_bench_sweep

    d = bench_sweep(points=args.points, progress=not args.json)
    _emit(args, d, format_bench_sweep(d))


def cmd_serve(args) -> None:
    from stribeck.server.main import serve
    from stribeck.web.panel import make_panel

    serve(args, panel=make_panel)


def _two_floats(text: str) -> tuple[float, float]:
    """``KP,KV`` -> (kp, kv); argparse turns the ValueError into a usage error."""
    parts = text.split(",")
    if len(parts) != 2:
        raise ValueError(text)
    return float(parts[0]), float(parts[1])


def _rig_options(s) -> None:
    s.add_argument("--rig", choices=("nominal", "standin"), default="nominal", help="the nominal rig or the stand-in")
    s.add_argument("--scenario", help="a scenario of stribeck/core/standin/scenarios (e.g. lab-rig) or a TOML file")
    s.add_argument("--effect", action="append", metavar="NAME[:key=value,...]", help="add an effect (repeatable)")
    s.add_argument("--seed", type=int, help="seed of the unit spread and the logger noise")
    s.add_argument("--no-spread", action="store_true", help="the datasheet's unit, no spread drawn from the seed")


def _positive_int(text: str) -> int:
    n = int(text)
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be 1 or more, got {n}")
    return n


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="stribeck", description="Simulated robot drive with friction and neural friction compensation.")
    sub = p.add_subparsers(title="commands", metavar="COMMAND", dest="cmd", required=True, parser_class=_Parser)

    def add(name, fn, help_):
        s = sub.add_parser(name, help=help_, description=help_)
        s.add_argument("--json", action="store_true", help="print one JSON object")
        s.set_defaults(fn=fn)
        return s

    s = add("identify", cmd_identify, "constant-velocity sweep: 136 velocity-current pairs + stiction points")
    s.add_argument("--out", metavar="FILE", help="write the pairs as JSON (input of `train --data`)")
    s = add("train", cmd_train, "train the friction network with Levenberg-Marquardt")
    s.add_argument("--data", metavar="FILE", help="identification JSON from `identify --out` (default: identify now)")
    s.add_argument("--out", metavar="FILE", help="write the trained weights as JSON (W1, W2, mask)")
    s.add_argument("--no-baselines", action="store_true", help="skip the LBFGS and Adam comparison")
    s = add("track", cmd_track, "track 12 sin(2.5 t) rps and report the RMS error per cycle")
    s.add_argument(
        "--controller", choices=("pid", "nfl", "nfl_adaptive", "lugre"), required=True, help="the controller tracking"
    )
    s.add_argument("--gains", choices=("sim", "exp"), default="sim", help="the paper's simulation or experiment gains")
    s.add_argument("--weights", default="paper", help="paper | trained | FILE (JSON with W1 and W2)")
    s.add_argument(
        "--cycles", type=int, default=20, help="cycles of the reference (one is 2 pi / 2.5 s) to run and score"
    )
    for g, unit in (
        ("kp", "pid: A/rps, nfl: 1/s^2"),
        ("ki", "A/rev"),
        ("kd", "A*s/rps"),
        ("kv", "1/s"),
        ("n", "rad/s"),
    ):
        s.add_argument(f"--{g}", type=float, help=f"override gain {g} [{unit}]")
    _rig_options(s)
    s = add("compare", cmd_compare, "the compensations side by side on one rig and task: RMS error per cycle")
    s.add_argument("--task", default="paper", help="paper, low-velocity, reversals or payload-step")
    s.add_argument("--gains", choices=("sim", "exp"), default="exp", help="the paper's simulation or experiment gains")
    s.add_argument("--cycles", type=int, default=20, help="cycles of the task's reference to run and score")
    s.add_argument("--rows", metavar="A,B", help="only these compensations (default: all; labels as in the JSON)")
    s.add_argument(
        "--outer",
        metavar="KP,KV",
        type=_two_floats,
        help="the compensations' outer loop kp [1/s^2], kv [1/s] instead of the gain set's (pid and nfl-paper keep it)",
    )
    s.add_argument("--out", metavar="DIR", help="write the figures (PNG) into DIR")
    _rig_options(s)
    s = add("table1", cmd_table1, "identify -> train -> track: the paper's Table 1 beside ours")
    s.add_argument("--plot", metavar="DIR", help="write Fig. 5 and Fig. 10 as PNG into DIR")
    s.add_argument("--no-baselines", action="store_true", help="skip the LBFGS and Adam comparison")
    s = add("bench", cmd_bench, "time the closed loop headless against plain Python and python-control")
    s.add_argument("--quick", action="store_true", help="fewer repeats and shorter baselines")
    _rig_options(s)
    s = add("record", cmd_record, "run a protocol headless and write what the rig's logger records")
    _rig_options(s)
    s.add_argument("--protocol", choices=PROTOCOLS, required=True, help="what the recorded run does")
    s.add_argument("--rate", type=float, default=1000.0, help="sample rate [Hz], interval means, up to 10000")
    s.add_argument("--label", action="store_true", help="write the effects and their parameters into the metadata")
    s.add_argument("--out", metavar="FILE", help="FILE.csv (interchange CSV) or FILE.mcap")
    s = add("diagnose", cmd_diagnose, "where, why and how far a recording departs from the simulation")
    s.add_argument("file", help="an interchange CSV or an MCAP recording")
    s.add_argument(
        "--adapter",
        choices=("emps", "hsm150", "rack-pinion"),
        help="a real data set's units, columns and controller (hsm150, rack-pinion: FILE is its folder)",
    )
    s.add_argument("--validate", metavar="FILE2", help="score the fitted models on a second recording (with --adapter)")
    s.add_argument("--report", metavar="DIR", help="write PNG figures and index.html into DIR")
    s.add_argument("--device", default="cpu", help="torch device for the batched fits (cpu, cuda)")
    s = add("gap-benchmark", cmd_gap_benchmark, "the diagnosis on stand-in recordings whose effect it is not told")
    s.add_argument("--seed", type=int, default=1, help="seed of the cases (the thresholds were set on seed 1000)")
    s.add_argument("--cases", type=int, default=2, help="draws of each effect (and null cases)")
    s.add_argument(
        "--probe",
        choices=("gap-probe", "gap-probe-slow"),
        default="gap-probe",
        help="the protocol of the gap-probe cases (gap-probe adds null slow probes for F_S and omega_s)",
    )
    s.add_argument("--scheduler", metavar="tcp://HOST:8786", help="run the cases on this Dask cluster")
    s.add_argument("--workers", type=_positive_int, help="run the cases on a local Dask cluster of N worker processes")
    s = add("sweep", cmd_sweep, "run a grid or random design of track / diagnose tasks on Dask into a Parquet dataset")
    s.add_argument("spec", nargs="?", help="the sweep spec (TOML); see --example")
    s.add_argument("--example", metavar="NAME", help="print an example spec (kv-payload)")
    s.add_argument("--scheduler", metavar="tcp://HOST:8786", help="an existing Dask cluster (default: a local one)")
    s.add_argument(
        "--workers", type=int, help="worker processes of the local cluster (default: one per core; 0: in this process)"
    )
    s.add_argument("--out", metavar="DIR.parquet", help="the results dataset, a folder (default: NAME.parquet)")
    s.add_argument("--resume", action="store_true", help="run only the points not yet in --out")
    s.add_argument("--batch", type=_positive_int, help="points per task (default: about 1 s of work each)")
    s = add("sweep-plot", cmd_sweep_plot, "heat map and line plot of a sweep's results")
    s.add_argument("dataset", help="a results dataset written by `stribeck sweep`")
    s.add_argument("--x", required=True, help="parameter column on the x axis (e.g. gains.nfl.kv)")
    s.add_argument("--y", help="parameter column on the y axis of the heat map, one line each in the line plot")
    s.add_argument("--value", default="mean_rms_rps", help="result column to show (default mean_rms_rps)")
    s.add_argument("--out", default="sweep.png", help="the PNG to write")
    s = add("bench-sweep", cmd_bench_sweep, "sweep throughput with 1 and 2 workers, engine overhead, batched rigs")
    s.add_argument("--points", type=_positive_int, default=160, help="track points per measured run")
    s = add("serve", cmd_serve, "run the rig in real time behind the REST/websocket API (and the panel)")
    s.add_argument("--host", default="127.0.0.1", help="bind address (default loopback only)")
    s.add_argument("--port", type=int, default=8000, help="API port")
    s.add_argument("--panel-port", type=int, default=8080, help="panel port")
    s.add_argument("--no-panel", action="store_true", help="API only")
    s.add_argument(
        "--max-clients",
        type=_positive_int,
        default=64,
        help="websocket clients at once (default 64); one more is closed with code 1013",
    )
    s.add_argument(
        "--max-browsers",
        type=_positive_int,
        default=8,
        help="panel browsers at once (default 8); one more is refused with a notice and tries again each second",
    )
    s.add_argument("--token", help="commands need this token (or set STRIBECK_TOKEN)")
    s.add_argument("--recordings", default="recordings", help="folder for captures")
    s.add_argument("--paramsets", default="paramsets", help="folder for saved parameter sets")
    s.add_argument("--speed", choices=("1", "10", "max"), default="1", help="x1, x10 or as fast as possible")
    s.add_argument(
        "--loop",
        choices=("process", "thread"),
        default="process",
        help="the loop in a process of its own (default: its own interpreter lock) or a thread of the server's",
    )
    s = add("trace", cmd_trace, "what a recording holds (info) or convert it (export --csv)")
    s.add_argument("action", choices=("info", "export"), help="info: what the recording holds; export: convert it")
    s.add_argument("file", help="an MCAP recording")
    s.add_argument("--csv", action="store_true", help="export as the interchange CSV")
    s.add_argument("--out", help="output file (default: FILE with .csv)")
    s = add("bench-capture", cmd_bench_capture, "writer throughput and loop lateness during a full-rate capture")
    s.add_argument("--duration", type=float, default=20.0, help="length of the live full-rate capture [s]")
    s = add(
        "bench-server",
        cmd_bench_server,
        "loop lateness, round trip, cost per watcher and speed max with websocket clients and browsers",
    )
    s.add_argument("--seconds", type=float, default=60.0, help="length of each phase [s]")
    s.add_argument("--browsers", type=int, default=3, help="browsers for the panel phases (0 = skip; needs chromium)")
    s = add("soak", cmd_soak, "the server at real time for a long while under clients, a browser, captures, jobs")
    s.add_argument("--minutes", type=float, default=60.0, help="how long [min] (5 for a quick look)")
    s.add_argument("--seed", type=int, default=0, help="seed of the clients' comings and goings")
    s.add_argument("--no-browser", action="store_true", help="without the panel browser")
    s.add_argument(
        "--trace-memory",
        action="store_true",
        help="trace the server's memory from minute 1 (tracemalloc): what it holds at half time, what grew after",
    )
    _list_instruments_apart(p, sub)
    return p


INSTRUMENTS = ("bench", "bench-sweep", "bench-capture", "bench-server", "soak")
"""the benchmark and soak commands (stribeck.bench): listed apart in --help"""


def _list_instruments_apart(p: argparse.ArgumentParser, sub) -> None:
    """--help lists the product's commands, then the instruments under a heading of their own:
    argparse lists one subparsers action, whose parsers stay reachable by name."""
    bench = [a for a in sub._choices_actions if a.dest in INSTRUMENTS]
    sub._choices_actions = [a for a in sub._choices_actions if a.dest not in INSTRUMENTS]
    width = max(len(a.dest) for a in bench) + 2
    p.epilog = "benchmarks and soak:\n" + "\n".join(f"  {a.dest:<{width}}{a.help}" for a in bench)
    p.formatter_class = argparse.RawDescriptionHelpFormatter


def main(argv: list[str] | None = None) -> int:
    use_numba_cache_dir()  # before any compiled module is imported
    args = build_parser().parse_args(argv)
    if getattr(args, "cycles", 1) is not None and getattr(args, "cycles", 1) < 1:
        print("stribeck: error: --cycles must be >= 1", file=sys.stderr)
        return 2
    try:
        args.fn(args)
    except StribeckError as exc:
        print(f"stribeck: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
