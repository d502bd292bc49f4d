"""What one point of a sweep runs, as plain functions of (spec, point) that return a row.

:func:`run_batch` is what the engine sends to a worker: it pins torch and numba to one
thread first (so a point gives the same bits on any worker and in the sequential run), runs
its points one after the other and returns one row per point. A point that raises is a row
with its ``error``; a protective trip is a result (``trip``), not an error.
"""

from __future__ import annotations

import contextlib
import math
import os
import socket
import sys
import time
from dataclasses import replace
from functools import cache

import numpy as np

from stribeck.core.params import GAIN_SETS, NOMINAL_RIG, TRIP_LIMITS
from stribeck.core.proc import one_math_thread
from stribeck.core.sweep.spec import Point, SweepSpec

THREAD_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}
"""the environment of a worker process: its BLAS, OpenMP and numba pools at one thread"""
MALLOC_ENV = {"MALLOC_MMAP_THRESHOLD_": str(32 << 20), "MALLOC_TRIM_THRESHOLD_": str(128 << 20)}
"""glibc's heap in a worker. Dask's nanny sets MALLOC_TRIM_THRESHOLD_=65536, which also stops
glibc raising its mmap threshold: every 4 MB column of a 20-cycle trace is then mapped, faulted
in and unmapped again: 20 track points took 1.63 s in such a worker, 1.19 s in a plain
process (twice the page faults). Arrays below 32 MiB come from the heap, which keeps up to
128 MiB free."""


@contextlib.contextmanager
def environ(values: dict[str, str]):
    """``values`` in this process's environment meanwhile (what the worker processes started
    meanwhile inherit); each variable as it was afterwards. Left behind, NUMBA_NUM_THREADS=1
    breaks this process's next compilation of a parallel function: numba rereads it then and
    refuses a value other than its launched pool's."""
    saved = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def pin_threads(torch_too: bool = True) -> None:
    """BLAS, OpenMP, torch and numba at one thread in this process (idempotent)."""
    import numba

    one_math_thread()

    if numba.get_num_threads() != 1:
        numba.set_num_threads(1)
    if torch_too or "torch" in sys.modules:
        import torch

        if torch.get_num_threads() != 1:
            torch.set_num_threads(1)


@cache
def versions() -> str:
    """``name version`` of what decides a result, comma separated"""
    from importlib.metadata import PackageNotFoundError, version

    out = []
    for name in ("stribeck", "numpy", "numba", "torch", "scipy"):
        try:
            out.append(f"{name} {version(name)}")
        except PackageNotFoundError:
            out.append(f"{name} -")
    out.append(f"python {sys.version.split()[0]}")
    return ", ".join(out)


def unit_seed(spec: SweepSpec, values: dict) -> int:
    return int(spec.setting("unit.seed", values, spec.seed))


def point_standin(spec: SweepSpec, values: dict):
    """The stand-in unit of a point (None on the nominal rig): the scenario's effects, the
    point's effects over them (``effects.NAME = false`` drops one), the spread from the unit seed."""
    from stribeck.core.standin.effects import make_effect
    from stribeck.core.standin.model import Standin, UnitSpread
    from stribeck.core.standin.scenarios import load_scenario

    if spec.rig == "nominal":
        return None
    scenario = spec.setting("scenario", values, "none")
    chosen = {e.name: e for e in (load_scenario(scenario) if scenario != "none" else ())}
    settings = {**spec.base, **values}
    names = {p.split(".")[1] for p in settings if p.startswith("effects.")}
    for name in sorted(names):
        on = settings.get(f"effects.{name}", True)
        kw = {p.split(".")[2]: v for p, v in settings.items() if p.startswith(f"effects.{name}.")}
        if not on:
            chosen.pop(name, None)
            continue
        base = chosen[name].params() if name in chosen else {}
        chosen[name] = make_effect(name, **{**base, **kw})
    spread = UnitSpread() if spec.setting("spread", values, True) else None
    name = scenario if scenario != "none" else "standin"
    return Standin.unit(tuple(chosen.values()), seed=unit_seed(spec, values), spread=spread, name=name)


def _gains(spec: SweepSpec, values: dict):
    controller = spec.setting("controller", values, "nfl")
    g = GAIN_SETS[spec.setting("gain_set", values, "sim")][controller]
    settings = {**spec.base, **values}
    kw = {p.split(".")[2]: v for p, v in settings.items() if p.startswith(f"gains.{controller}.")}
    return controller, replace(g, **kw)


def _weights(spec: SweepSpec, values: dict):
    from stribeck.core.network.model import PAPER_WEIGHTS, make_weights

    settings = {**spec.base, **values}
    W1, W2 = PAPER_WEIGHTS.W1.copy(), PAPER_WEIGHTS.W2.copy()
    touched = False
    for p, v in settings.items():
        parts = p.split(".")
        if parts[0] != "weights":
            continue
        touched = True
        if parts[1] == "W1":
            W1[int(parts[2]), int(parts[3])] = v
        else:
            W2[int(parts[2])] = v
    return make_weights(W1, W2, PAPER_WEIGHTS.mask) if touched else PAPER_WEIGHTS


def _reference(spec: SweepSpec, values: dict):
    from stribeck.core.reference import PAPER_REFERENCE, Sine

    a = spec.setting("reference.amplitude_rps", values, PAPER_REFERENCE.amplitude_rps)
    f = spec.setting("reference.frequency_rad_s", values, PAPER_REFERENCE.frequency_rad_s)
    return Sine(a, f)


def trip_of(trace, rig=NOMINAL_RIG, limits=TRIP_LIMITS) -> str | None:
    """The protective trip the server's loop would have raised over the whole run, in the order
    it checks (non_finite, overspeed, travel_limit, following_error, saturation), or None."""
    from stribeck.core.trips import scan_block

    finite, w_max, outward, end_stop, longest, _, peak, _ = scan_block(
        trace["omega"], trace["u"], trace["theta"], trace["x"], trace["friction_hat"], trace["error"],
        limits.travel_limit_m, rig.stroke_rev, limits.following_error_rps, rig.i_max_A, 0, 0,
    )  # fmt: skip
    if not finite:
        return "non_finite"
    if w_max > limits.overspeed_rps:
        return "overspeed"
    if outward or end_stop:
        return "travel_limit"
    if longest * rig.dt_s > limits.following_error_s:
        return "following_error"
    if peak * rig.dt_s > limits.saturation_s:
        return "saturation"
    return None


def _track_result(r) -> dict:
    rms = np.asarray(r.cycle_rms_rps, dtype=float)
    err = r.trace["error"]
    return {
        "mean_rms_rps": float(np.mean(rms)) if rms.size else math.nan,
        "last_rms_rps": float(rms[-1]) if rms.size else math.nan,
        "cycle_rms_rps": rms.tolist(),
        "max_abs_error_rps": float(np.max(np.abs(err))) if err.size else math.nan,
        "trip": trip_of(r.trace),
    }


def run_track(spec: SweepSpec, values: dict) -> dict:
    from stribeck.core.experiments.track import track

    controller, gains = _gains(spec, values)
    cycles = int(spec.setting("cycles", values, 20))
    sd = point_standin(spec, values)
    r = track(controller, gains, _weights(spec, values), cycles=cycles, reference=_reference(spec, values), standin=sd)
    return _track_result(r)


def run_diagnose(spec: SweepSpec, values: dict) -> dict:
    from stribeck.core.diagnosis.pipeline import diagnose
    from stribeck.core.recording.record import record

    sd = point_standin(spec, values)
    seed = unit_seed(spec, values)
    tr = record(spec.setting("protocol", values, "gap-probe"), sd, seed=seed)  # no labels: the diagnosis is not told
    doc = diagnose(tr, closed_loop=False).to_json()
    truth = [e.name for e in sd.effects]
    by_name = {e["name"]: e for e in doc["effects"]}
    first = truth[0] if truth else None
    return {
        "truth": ",".join(truth),
        "top_effect": doc["top_effect"],
        "found": ",".join(doc["found"]),
        "correct": doc["top_effect"] == first if truth else doc["top_effect"] is None,
        "heldout_shrink": by_name[first]["heldout_shrink"] if first in by_name else None,
        "unexplained": doc["gap"]["unexplained"],
    }


def run_identify_train_track(spec: SweepSpec, values: dict) -> dict:
    from stribeck.core.experiments.identify import identify
    from stribeck.core.experiments.track import track
    from stribeck.core.experiments.train import train
    from stribeck.core.loop import ClosedLoop, LoopConfig

    sd = point_standin(spec, values)
    ident = identify(ClosedLoop(LoopConfig(controller="pi", standin=sd)) if sd is not None else None)
    t = train(ident, baselines=False)
    controller, gains = _gains(spec, values)
    cycles = int(spec.setting("cycles", values, 20))
    r = track(controller, gains, t.lm.weights, cycles=cycles, reference=_reference(spec, values), standin=sd)
    return {**_track_result(r), "train_sse_A2": float(t.lm.final_sse), "train_epochs": int(t.lm.epochs)}


RUNNERS = {"track": run_track, "diagnose": run_diagnose, "identify-train-track": run_identify_train_track}


def run_point(spec: SweepSpec, point: Point) -> dict:
    """One row: the point, its parameters, its results (or its error), seed, timing, versions."""
    t0 = time.perf_counter()
    row = {"point": point.index, **point.values}
    try:
        row.update(RUNNERS[spec.task](spec, point.values))
        row["error"] = None
    except Exception as exc:  # a failed point is a row, not the end of the sweep
        row["error"] = f"{type(exc).__name__}: {exc}"
    row["elapsed_s"] = time.perf_counter() - t0
    row["seed"] = unit_seed(spec, point.values)
    row["spec_hash"] = spec.hash
    row["task"] = spec.task
    row["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    row["versions"] = versions()
    row["finished_unix_s"] = time.time()
    return row


def run_batch(spec: SweepSpec, points: list[Point]) -> list[dict]:
    """The unit of work sent to a worker: several points in a row (about a second's worth)."""
    pin_threads(torch_too=spec.task != "track")
    return [run_point(spec, p) for p in points]
