"""Many runs at once: ``sweep`` (a design of tasks on Dask into a Parquet dataset) and
``sweep-plot`` (its heat map and line plot)."""

from __future__ import annotations

from stribeck.cli.common import emit
from stribeck.core.errors import StribeckError


def cmd_sweep(args) -> None:
    from stribeck.core.sweep.spec import example_text, load_spec

    if args.example:
        if args.spec:
            raise StribeckError("give a SPEC.toml or --example NAME, not both")
        text = example_text(args.example)
        emit(args, {"example": args.example, "spec": text}, text.rstrip("\n"))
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
    emit(args, d, format_sweep(d))


def cmd_sweep_plot(args) -> None:
    from stribeck.core.sweep.plot import sweep_plot

    d = sweep_plot(args.dataset, args.x, args.y, args.value, args.out)
    emit(args, d, f"wrote {d['out']}: {d['value']} from {d['rows']} rows")
