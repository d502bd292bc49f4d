"""The benchmark and soak commands: each runs an instrument of ``stribeck.bench`` (which no
product module imports) and prints its figures."""

from __future__ import annotations

from stribeck.cli.common import emit, standin


def cmd_bench(args) -> None:
    from stribeck.bench.loop import bench, bench_standin, format_bench, format_bench_standin

    if args.rig == "standin":
        if not args.scenario and not args.effect:
            args.scenario = "lab-rig"
        d = bench_standin(standin(args), repeats=2 if args.quick else 5)
        emit(args, d, format_bench_standin(d))
        return
    d = bench(quick=args.quick)
    emit(args, d, format_bench(d))


def cmd_bench_sweep(args) -> None:
    from stribeck.bench.sweep import bench_sweep, format_bench_sweep

    d = bench_sweep(points=args.points, progress=not args.json)
    emit(args, d, format_bench_sweep(d))


def cmd_bench_capture(args) -> None:
    from stribeck.bench.capture import bench_capture, format_bench_capture

    d = bench_capture(duration_s=args.duration)
    emit(args, d, format_bench_capture(d))


def cmd_bench_server(args) -> None:
    from stribeck.bench.server import bench_server, format_bench_server

    d = bench_server(seconds=args.seconds)
    text = format_bench_server(d)
    if args.browsers:
        from stribeck.bench.panel import bench_panel, format_bench_panel

        d["panel"] = bench_panel(n_browsers=args.browsers, seconds=args.seconds)
        text += "\n" + format_bench_panel(d["panel"])
    emit(args, d, text)


def cmd_soak(args) -> None:
    from stribeck.bench.soak import format_soak, soak

    say = (lambda line: None) if args.json else (lambda line: print(line, flush=True))
    d = soak(
        minutes=args.minutes, seed=args.seed, browser=not args.no_browser, progress=say, trace_memory=args.trace_memory
    )
    emit(args, d, format_soak(d))
