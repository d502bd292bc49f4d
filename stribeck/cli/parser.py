"""The argument parser: every command, its options and the function that runs it. ``--help``
lists the product's commands first and the instruments (``INSTRUMENTS``) apart."""

from __future__ import annotations

import argparse
import math
import sys

from stribeck.cli.diagnosis import cmd_diagnose, cmd_gap_benchmark
from stribeck.cli.experiments import cmd_compare, cmd_identify, cmd_table1, cmd_track, cmd_train
from stribeck.cli.instruments import cmd_bench, cmd_bench_capture, cmd_bench_server, cmd_bench_sweep, cmd_soak
from stribeck.cli.recordings import cmd_record, cmd_trace
from stribeck.cli.serve import cmd_serve
from stribeck.cli.sweeps import cmd_sweep, cmd_sweep_plot
from stribeck.core.names import EXPORT_FORMATS, GAP_CASE_KINDS, PROTOCOLS
from stribeck.server.ratebound import COMMANDS_PER_S

INSTRUMENTS = ("bench", "bench-sweep", "bench-capture", "bench-server", "soak")
"""the benchmark and soak commands (stribeck.bench): listed apart in --help"""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, no usage dump
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def _two_floats(text: str) -> tuple[float, float]:
    """``KP,KV`` -> (kp, kv); argparse turns the ValueError into a usage error."""
    parts = text.split(",")
    if len(parts) != 2:
        raise ValueError(text)
    return float(parts[0]), float(parts[1])


def _positive_int(text: str) -> int:
    n = int(text)
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be 1 or more, got {n}")
    return n


def _positive_float(text: str) -> float:
    x = float(text)
    if not (x > 0 and math.isfinite(x)):
        raise argparse.ArgumentTypeError(f"must be a finite number over 0, got {text}")
    return x


def _kinds(text: str) -> tuple[str, ...]:
    kinds = tuple(k.strip() for k in text.split(",") if k.strip())
    unknown = [k for k in kinds if k not in GAP_CASE_KINDS]
    if unknown or not kinds:
        raise argparse.ArgumentTypeError(f"unknown kinds {unknown}; choose from {', '.join(GAP_CASE_KINDS)}")
    return kinds


def _rig_options(s) -> None:
    s.add_argument("--rig", choices=("nominal", "standin"), default="nominal", help="the nominal rig or the stand-in")
    s.add_argument("--scenario", help="a scenario of stribeck/core/standin/scenarios (e.g. lab-rig) or a TOML file")
    s.add_argument("--effect", action="append", metavar="NAME[:key=value,...]", help="add an effect (repeatable)")
    s.add_argument("--seed", type=int, help="seed of the unit spread and the logger noise")
    s.add_argument("--no-spread", action="store_true", help="the datasheet's unit, no spread drawn from the seed")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="stribeck", description="Simulated robot drive with friction and neural friction compensation.")
    sub = p.add_subparsers(title="commands", metavar="COMMAND", dest="cmd", required=True, parser_class=_Parser)

    def add(name, fn, help_):
        s = sub.add_parser(name, help=help_, description=help_)
        s.add_argument("--json", action="store_true", help="print one JSON object")
        s.set_defaults(fn=fn)
        return s

    # registered in this order: a usage error lists the choices so; --help lists the instruments apart
    _experiment_commands(add)
    _record_commands(add)
    _diagnosis_commands(add)
    _sweep_commands(add)
    _serve_commands(add)
    _server_instruments(add)
    _list_instruments_apart(p, sub)
    return p


def _experiment_commands(add) -> None:
    """The paper's experiments, the compensations beside them and the compiled loop's timing."""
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


def _record_commands(add) -> None:
    s = add("record", cmd_record, "run a protocol headless and write what the rig's logger records")
    _rig_options(s)
    s.add_argument("--protocol", choices=PROTOCOLS, required=True, help="what the recorded run does")
    s.add_argument("--rate", type=float, default=1000.0, help="sample rate [Hz], interval means, up to 10000")
    s.add_argument("--label", action="store_true", help="write the effects and their parameters into the metadata")
    s.add_argument("--out", metavar="FILE", help="FILE.csv (interchange CSV) or FILE.mcap")


def _diagnosis_commands(add) -> None:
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
    s.add_argument(
        "--kinds",
        type=_kinds,
        default=GAP_CASE_KINDS,
        metavar="K1,K2",
        help=f"only these case kinds, comma-separated (default: all of {','.join(GAP_CASE_KINDS)})",
    )
    s.add_argument("--scheduler", metavar="tcp://HOST:8786", help="run the cases on this Dask cluster")
    s.add_argument("--workers", type=_positive_int, help="run the cases on a local Dask cluster of N worker processes")


def _sweep_commands(add) -> None:
    """``sweep``, ``sweep-plot`` and the sweep's benchmark, ``bench-sweep``."""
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


def _serve_commands(add) -> None:
    """``serve``, then ``trace`` (what its captures hold)."""
    s = add("serve", cmd_serve, "run the rig in real time behind the REST/websocket API (and the panel)")
    s.add_argument("--host", default="127.0.0.1", help="bind address (default loopback only)")
    s.add_argument("--port", type=int, default=8000, help="API port")
    s.add_argument("--panel-port", type=int, default=8080, help="panel port")
    s.add_argument("--no-panel", action="store_true", help="API only")
    s.add_argument(
        "--foxglove-port",
        type=int,
        default=8765,
        help="Foxglove WebSocket port (default 8765, the Foxglove app's own): ws://HOST:PORT in Foxglove or Lichtblick",
    )
    s.add_argument("--no-foxglove", action="store_true", help="no Foxglove server")
    s.add_argument(
        "--max-clients",
        type=_positive_int,
        default=64,
        help="websocket clients at once (default 64); one more is closed with code 1013",
    )
    s.add_argument(
        "--max-commands-per-s",
        type=_positive_float,
        default=COMMANDS_PER_S,
        help="each client's command rate (default 200/s, bursts of half a second's); past it, 429 or an error",
    )
    s.add_argument(
        "--max-browsers",
        type=_positive_int,
        default=8,
        help="panel browsers at once (default 8); one more is refused with a notice and tries again each second",
    )
    s.add_argument(
        "--no-animate",
        action="store_true",
        help="start with the 3-D view paused (for browsers without a GPU); the Experiment tab turns it on",
    )
    s.add_argument(
        "--token",
        help="commands need this token (or set STRIBECK_TOKEN); beyond loopback, without one, the server makes one",
    )
    s.add_argument(
        "--allow-no-token",
        action="store_true",
        help="serve beyond loopback without a token: anyone who reaches the ports drives the rig",
    )
    s.add_argument("--ssl-certfile", metavar="PEM", help="serve https, wss and Foxglove over TLS with this certificate")
    s.add_argument("--ssl-keyfile", metavar="PEM", help="the certificate's private key")
    s.add_argument("--recordings", default="recordings", help="folder for captures")
    s.add_argument("--paramsets", default="paramsets", help="folder for saved parameter sets")
    s.add_argument("--speed", choices=("1", "10", "max"), default="1", help="x1, x10 or as fast as possible")
    s.add_argument(
        "--loop",
        choices=("process", "thread"),
        default="process",
        help="the loop in a process of its own (default: its own interpreter lock) or a thread of the server's",
    )
    s = add("trace", cmd_trace, "what a recording holds (info) or convert it (export --format csv|mf4|mat)")
    s.add_argument("action", choices=("info", "export"), help="info: what the recording holds; export: convert it")
    s.add_argument("file", help="an MCAP recording")
    s.add_argument("--format", choices=EXPORT_FORMATS, help="export as the interchange CSV, ASAM MDF 4 or MATLAB .mat")
    s.add_argument("--csv", action="store_true", help="the same as --format csv")
    s.add_argument("--out", help="output file (default: FILE with the format's suffix)")


def _server_instruments(add) -> None:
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


def _list_instruments_apart(p: argparse.ArgumentParser, sub) -> None:
    """--help lists the product's commands, then the instruments under a heading of their own:
    argparse lists one subparsers action, whose parsers stay reachable by name."""
    bench = [a for a in sub._choices_actions if a.dest in INSTRUMENTS]
    sub._choices_actions = [a for a in sub._choices_actions if a.dest not in INSTRUMENTS]
    width = max(len(a.dest) for a in bench) + 2
    p.epilog = "benchmarks and soak:\n" + "\n".join(f"  {a.dest:<{width}}{a.help}" for a in bench)
    p.formatter_class = argparse.RawDescriptionHelpFormatter
