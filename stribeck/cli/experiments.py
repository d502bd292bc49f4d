"""The paper's experiments and the compensations beside them: ``identify``, ``train``,
``track``, ``compare`` and ``table1``."""

from __future__ import annotations

import json
from pathlib import Path

from stribeck.cli.common import emit, load_identification, standin, weights
from stribeck.core.errors import StribeckError


def cmd_identify(args) -> None:
    from stribeck.core.experiments.identify import identify

    r = identify()
    doc = r.to_json()
    if args.out:
        Path(args.out).write_text(json.dumps(doc, indent=1))
    emit(
        args,
        doc,
        f"{r.pairs} pairs over {r.duration_s:.1f} s simulated, max |x| {r.max_abs_x_m:.3f} m, "
        f"breakaway {r.stiction_current_A[0]:.4f} / {r.stiction_current_A[1]:.4f} A"
        + (f"; written to {args.out}" if args.out else ""),
    )


def cmd_train(args) -> None:
    from stribeck.core.experiments.identify import identify
    from stribeck.core.experiments.train import train

    data = load_identification(args.data) if args.data else identify()
    t = train(data, baselines=not args.no_baselines, progress=not args.json)
    doc = t.to_json()
    if args.out:
        from stribeck.core.network.model import weights_to_json

        Path(args.out).write_text(json.dumps(weights_to_json(t.lm.weights), indent=1))
    W1, W2 = doc["W1"], doc["W2"]
    emit(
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
    sd = standin(args)
    r = track(args.controller, gains, weights(args.weights), cycles=args.cycles, standin=sd)
    doc = {
        "rig": args.rig if sd is None else sd.name,
        "controller": args.controller,
        "gains": args.gains,
        "weights": args.weights,
        "mean_rms_rps": r.mean_rms_rps,
        "cycle_rms_rps": r.cycle_rms_rps.tolist(),
        "cycles": args.cycles,
    }
    emit(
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
    sd = standin(args)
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
    emit(args, doc, text)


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
    emit(args, doc, format_table1(doc) + ("\nplots: " + ", ".join(doc["plots"]) if args.plot else ""))
