"""``stribeck bench-sweep``: what the engine costs and what it gains, on this machine.

- tasks/s and points/s of the same ``track`` sweep with 1 and with 2 local workers (target:
  2 workers >= 1.6 x one);
- the engine's overhead per task: (wall time of the 1-worker run - the points' own time
  measured inside the worker) / the points' own time (target < 5 %), and the 1-worker wall
  time against the same batches run sequentially in this process (the baseline);
- many rigs in one compiled call (numba ``prange`` over rigs) against the single-rig loop,
  per core (target >= 0.7).

JIT warm-up is left out: every worker runs one point before the clock starts, and so does
this process before the sequential baseline. Cluster start-up is left out too (reported).
"""

from __future__ import annotations

import os
import tempfile
import time

import numpy as np

from stribeck.core.sweep.spec import parse_spec

TARGETS = {"scaling_2_over_1": 1.6, "overhead_share": 0.05, "batched_per_core_ratio": 0.7}

BENCH_SPEC = """
name = "bench-sweep"
task = "track"
seed = 7
[base]
controller = "nfl"
rig = "nominal"
cycles = 20
[random]
points = {points}
"gains.nfl.kv" = {{low = 300.0, high = 1500.0}}
"""


def _warm(client, spec) -> None:
    """One point on every worker: numba's cache loaded, torch/numba pinned, imports done."""
    from stribeck.core.sweep.tasks import run_batch

    pts = spec.points()[:1]
    futs = [
        client.submit(run_batch, spec, pts, workers=[w], pure=False, allow_other_workers=False)
        for w in client.nthreads()
    ]
    client.gather(futs)


def _engine_run(spec, n_workers: int) -> dict:
    from stribeck.core.sweep.engine import client_for, run_sweep
    from stribeck.core.sweep.store import read_dataset

    t0 = time.perf_counter()
    with client_for(None, n_workers) as client:
        client.wait_for_workers(n_workers)
        started = time.perf_counter() - t0
        _warm(client, spec)
        with tempfile.TemporaryDirectory() as d:
            s = run_sweep(spec, f"{d}/r.parquet", client=client, progress=False)
            t = read_dataset(f"{d}/r.parquet", columns=["elapsed_s", "worker", "mean_rms_rps"])
    own = float(np.sum(t.column("elapsed_s").to_numpy()))
    return {
        "workers": n_workers,
        "cluster_start_s": started,
        "wall_s": s["wall_s"],
        "tasks": s["tasks"],
        "points": s["written"],
        "tasks_per_s": s["tasks"] / s["wall_s"],
        "points_per_s": s["written"] / s["wall_s"],
        "points_own_s": own,
        "workers_used": len(set(t.column("worker").to_pylist())),
        "rms": t.column("mean_rms_rps").to_pylist(),
    }


def _sequential(spec, tasks_like: list[int]) -> dict:
    from stribeck.core.sweep.engine import batches, point_cost_s
    from stribeck.core.sweep.tasks import pin_threads, run_batch

    pin_threads(torch_too=False)
    pts = spec.points()
    run_batch(spec, pts[:1])  # warm-up
    cut = batches(pts, point_cost_s(spec), 1)
    t0 = time.perf_counter()
    rows = [r for b in cut for r in run_batch(spec, b)]
    wall = time.perf_counter() - t0
    return {"wall_s": wall, "points_per_s": len(rows) / wall, "rms": [r["mean_rms_rps"] for r in rows]}


def _warm_process(spec_text: str) -> None:
    from stribeck.core.sweep.tasks import pin_threads, run_batch

    pin_threads(torch_too=False)
    spec = parse_spec(spec_text, "bench-sweep")
    run_batch(spec, spec.points()[:1])


def _raw_processes(spec_text: str, n: int) -> dict:
    """The same batches on ``n`` plain processes (no engine): the scaling this machine gives
    now, whatever else runs on it."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    from stribeck.core.sweep.engine import batches, point_cost_s
    from stribeck.core.sweep.tasks import MALLOC_ENV, THREAD_ENV, environ, run_batch

    spec = parse_spec(spec_text, "bench-sweep")
    cut = batches(spec.points(), point_cost_s(spec), n)
    # the environment first: the spawned processes inherit it, as Dask's do
    with (
        environ({**THREAD_ENV, **MALLOC_ENV}),
        ProcessPoolExecutor(
            n, mp_context=mp.get_context("spawn"), initializer=_warm_process, initargs=(spec_text,)
        ) as pool,
    ):
        list(pool.map(_warm_process, [spec_text] * n))
        t0 = time.perf_counter()
        rows = [r for part in pool.map(run_batch, [spec] * len(cut), cut) for r in part]
        wall = time.perf_counter() - t0
    return {"processes": n, "wall_s": wall, "points_per_s": len(rows) / wall}


def _batched(rigs: int) -> dict:
    import numba

    from stribeck.core.sweep.batched import track_many_rms, track_one_rms

    kv = np.linspace(300.0, 1500.0, rigs)
    track_many_rms(kv[:2])  # compile (or load from numba's cache)
    track_one_rms(float(kv[0]))
    t0 = time.perf_counter()
    one = np.array([track_one_rms(float(k)) for k in kv])
    single = time.perf_counter() - t0
    threads = os.cpu_count() or 1
    was = numba.get_num_threads()
    walls = {}
    try:
        for n in sorted({1, threads}):
            numba.set_num_threads(n)
            t0 = time.perf_counter()
            many = track_many_rms(kv)
            walls[n] = time.perf_counter() - t0
    finally:
        numba.set_num_threads(was)
    single_rate = rigs / single
    per_core = rigs / walls[threads] / threads
    return {
        "rigs": rigs,
        "threads": threads,
        "single_rig_loop_rigs_per_s": single_rate,
        "batched_one_thread_rigs_per_s": rigs / walls[1],
        "batched_one_thread_ratio": rigs / walls[1] / single_rate,
        "batched_rigs_per_s": rigs / walls[threads],
        "batched_per_core_rigs_per_s": per_core,
        "batched_per_core_ratio": per_core / single_rate,
        "max_rel_rms_difference": float(np.max(np.abs(many - one) / one)),
    }


def bench_sweep(points: int = 160, rigs: int = 16, progress: bool = True) -> dict:
    spec = parse_spec(BENCH_SPEC.format(points=points), "bench-sweep")
    say = print if progress else (lambda *a, **k: None)
    say(f"bench-sweep: {points} track points (20 cycles, nominal rig, NFL) ...", flush=True)
    seq = _sequential(spec, [])
    say(f"  sequential in this process: {seq['wall_s']:.2f} s", flush=True)
    one = _engine_run(spec, 1)
    say(f"  1 worker: {one['wall_s']:.2f} s", flush=True)
    two = _engine_run(spec, 2)
    say(f"  2 workers: {two['wall_s']:.2f} s", flush=True)
    raw = {n: _raw_processes(BENCH_SPEC.format(points=points), n) for n in (1, 2)}
    say(f"  plain processes: {raw[1]['wall_s']:.2f} s (1), {raw[2]['wall_s']:.2f} s (2)", flush=True)
    bat = _batched(rigs)
    same = seq["rms"] == one["rms"] == two["rms"]
    d = {
        "points": points,
        "cpu_count": os.cpu_count(),
        "load_average_1min": os.getloadavg()[0],
        "sequential": {k: v for k, v in seq.items() if k != "rms"},
        "one_worker": {k: v for k, v in one.items() if k != "rms"},
        "two_workers": {k: v for k, v in two.items() if k != "rms"},
        "scaling_2_over_1": two["tasks_per_s"] / one["tasks_per_s"],
        "plain_processes": raw,
        "plain_scaling_2_over_1": raw[2]["points_per_s"] / raw[1]["points_per_s"],
        "overhead_share": (one["wall_s"] - one["points_own_s"]) / one["points_own_s"],
        "overhead_per_task_ms": 1e3 * (one["wall_s"] - one["points_own_s"]) / one["tasks"],
        "one_worker_over_sequential": one["wall_s"] / seq["wall_s"],
        "rms_bit_identical": same,
        "batched": bat,
        "targets": TARGETS,
    }
    return d


def format_bench_sweep(d: dict) -> str:
    s, o, t, b = d["sequential"], d["one_worker"], d["two_workers"], d["batched"]
    tg = d["targets"]
    lines = [
        f"bench-sweep: {d['points']} track points (NFL, 20 cycles, nominal rig), {d['cpu_count']} cores, "
        f"load average {d['load_average_1min']:.2f} at the end",
        f"  sequential, this process (baseline)  {s['points_per_s']:7.2f} points/s   {s['wall_s']:.2f} s",
        f"  1 worker                             {o['points_per_s']:7.2f} points/s   {o['tasks_per_s']:.2f} tasks/s "
        f"({o['tasks']} tasks)   {o['wall_s']:.2f} s   x{o['points_per_s'] / s['points_per_s']:.2f} of baseline",
        f"  2 workers                            {t['points_per_s']:7.2f} points/s   {t['tasks_per_s']:.2f} tasks/s "
        f"({t['tasks']} tasks)   {t['wall_s']:.2f} s   x{t['points_per_s'] / s['points_per_s']:.2f} of baseline",
        f"  scaling, 2 workers / 1               {d['scaling_2_over_1']:7.2f} x          "
        f"(target >= {tg['scaling_2_over_1']})",
        f"  the same on 2 / 1 plain processes    {d['plain_scaling_2_over_1']:7.2f} x          "
        "(no engine: what the machine gives now)",
        f"  engine overhead per task             {100 * d['overhead_share']:7.2f} % of the task's own time "
        f"({d['overhead_per_task_ms']:.1f} ms a task; target < {100 * tg['overhead_share']:.0f} %)",
        f"  1 worker's wall / sequential         {d['one_worker_over_sequential']:7.3f}",
        f"  RMS bit for bit equal, all three     {d['rms_bit_identical']}",
        f"  cluster start (not timed above)      {o['cluster_start_s']:.1f} s (1 worker), "
        f"{t['cluster_start_s']:.1f} s (2 workers)",
        f"  {b['rigs']} rigs, single-rig loop (baseline) {b['single_rig_loop_rigs_per_s']:7.2f} rigs/s",
        f"  {b['rigs']} rigs in one compiled call, 1 thread {b['batched_one_thread_rigs_per_s']:7.2f} rigs/s = "
        f"x{b['batched_one_thread_ratio']:.2f} of baseline",
        f"  {b['rigs']} rigs in one compiled call     {b['batched_rigs_per_s']:7.2f} rigs/s on {b['threads']} threads, "
        f"{b['batched_per_core_rigs_per_s']:.2f} per core = x{b['batched_per_core_ratio']:.2f} of baseline "
        f"(target >= {tg['batched_per_core_ratio']}); RMS within {b['max_rel_rms_difference']:.1e} relative",
    ]
    return "\n".join(lines)
