"""Running a sweep: its points cut into batches of about a second, sent to Dask (a
``LocalCluster`` of worker processes on this machine, or an existing cluster at
``--scheduler``), the rows written to the dataset as each batch comes back.

Threads: the caller's thread submits the batches and waits on them; Dask's client runs its
own event-loop thread. Workers run :func:`stribeck.core.sweep.tasks.run_batch`; one thread each.
A worker that dies takes its batch with it; the scheduler gives the batch to another worker
(up to ``distributed.scheduler.allowed-failures`` times, then the batch's points are rows
with that error). ``workers=0`` runs the same batches in this process, with no engine.
"""

from __future__ import annotations

import logging
import math
import time
from asyncio import CancelledError
from collections.abc import Callable
from concurrent.futures import CancelledError as FutureCancelled
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass

from stribeck.core.errors import StribeckError
from stribeck.core.sweep.spec import Point, SweepSpec
from stribeck.core.sweep.store import ResultStore
from stribeck.core.sweep.tasks import MALLOC_ENV, THREAD_ENV, environ, pin_threads, run_batch

CONNECT_TIMEOUT_S = 5.0
"""an unreachable --scheduler is an error after this long [s]"""
TASK_TARGET_S = 1.0
"""batches are cut to take about this long [s]: a 20-cycle track takes ~36 ms, and each task
costs the engine a few ms of messages"""
POINT_COST_S = {"track": 0.0018, "diagnose": 10.0, "identify-train-track": 4.0}
"""the estimated cost of a point [s]; track: per cycle (20 cycles ~ 36 ms on the nominal rig)"""
STANDIN_FACTOR = 2.5
"""a stand-in tracks about this much slower than the nominal rig (more state, sub-steps)"""


class SchedulerError(StribeckError):
    """The Dask scheduler at --scheduler cannot be reached."""


def point_cost_s(spec: SweepSpec) -> float:
    """Estimated time of one point [s]."""
    c = POINT_COST_S[spec.task]
    if spec.task == "track":
        c *= spec.base.get("cycles", 20)
        if spec.rig == "standin":
            c *= STANDIN_FACTOR
    return c


def batches(points: list[Point], cost_s: float, workers: int, target_s: float = TASK_TARGET_S) -> list[list[Point]]:
    """Consecutive points in batches of about ``target_s``, but at least two batches per
    worker where there are enough points, so the workers share the tail of the sweep."""
    if not points:
        return []
    size = max(1, math.floor(target_s / cost_s))
    size = min(size, max(1, math.ceil(len(points) / (2 * max(workers, 1)))))
    return [points[i : i + size] for i in range(0, len(points), size)]


@contextmanager
def client_for(scheduler: str | None, workers: int | None):
    """A Dask client: on the cluster at ``scheduler``, or on a LocalCluster of ``workers``
    processes (one thread each; default: one per core) that closes with the block. Dask's
    own log is quiet meanwhile: what goes wrong is reported as one of our errors."""
    import distributed  # noqa: F401  (its import sets its loggers' levels: before ours)

    logs = [logging.getLogger(n) for n in ("distributed", "distributed.client", "distributed.utils")]
    levels = [log.level for log in logs]
    for log in logs:
        log.setLevel(logging.CRITICAL)
    with _client(scheduler, workers) as client:
        yield client
    # restored only after a clean close: a client that lost its scheduler still logs its
    # reconnection's end as the process exits, after our own error has said it all
    for log, level in zip(logs, levels, strict=True):
        log.setLevel(level)


@contextmanager
def _client(scheduler: str | None, workers: int | None):
    import dask
    from distributed import Client, LocalCluster

    if scheduler:
        if not scheduler.startswith(("tcp://", "tls://", "inproc://", "ws://", "wss://")) and ":" not in scheduler:
            raise SchedulerError(f"--scheduler {scheduler!r}: expected an address such as tcp://HOST:8786")
        try:
            with dask.config.set({"distributed.comm.timeouts.connect": f"{CONNECT_TIMEOUT_S}s"}):
                client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError) as exc:
            raise SchedulerError(
                f"--scheduler {scheduler}: no Dask scheduler answered within {CONNECT_TIMEOUT_S:g} s ({exc})"
            ) from None
        try:
            yield client
        finally:
            client.close()
        return
    import os

    n = workers or os.cpu_count() or 1
    # set before a worker process starts: glibc and the thread pools read them at start-up.
    # The nanny prefers a variable already in this process's environment (where an earlier
    # cluster's nanny leaves its own): ours go there too, for the cluster's lifetime (a worker
    # the nanny restarts reads them again).
    spawn_env = {**dask.config.get("distributed.nanny.pre-spawn-environ", {}), **THREAD_ENV, **MALLOC_ENV}
    with environ({**THREAD_ENV, **MALLOC_ENV}):
        with dask.config.set({"distributed.nanny.pre-spawn-environ": spawn_env}):
            cluster = LocalCluster(
                n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None, silence_logs=logging.ERROR
            )
        client = Client(cluster)
        try:
            yield client
        finally:
            client.close()
            cluster.close()


@dataclass
class Tally:
    """What the progress bar shows: points done, running and failed."""

    done: int = 0
    failed: int = 0
    running: int = 0


def _bar(total: int, show: bool):
    from tqdm import tqdm

    return tqdm(total=total, desc="sweep", unit="point", disable=not show, smoothing=0.1)


def _failed_rows(spec: SweepSpec, batch: list[Point], error: str) -> list[dict]:
    from stribeck.core.sweep.tasks import unit_seed, versions

    return [
        {"point": p.index, **p.values, "error": error, "seed": unit_seed(spec, p.values), "spec_hash": spec.hash,
         "task": spec.task, "versions": versions(), "finished_unix_s": time.time()}
        for p in batch
    ]  # fmt: skip


def run_sweep(
    spec: SweepSpec,
    out: str,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    resume: bool = False,
    progress: bool = True,
    batch_points: int | None = None,
    on_rows: Callable[[list[dict]], None] | None = None,
    client=None,
) -> dict:
    """Run every point of ``spec`` not yet in the dataset ``out``; returns a summary.
    ``client``: a Dask client to use as it is (the benchmark's warm workers)."""
    if workers is not None and workers < 0:
        raise StribeckError(f"--workers must be 0 or more, got {workers}")
    store = ResultStore(out, spec)
    done = store.done()
    if done and not resume:
        raise StribeckError(f"--out {out}: already holds {len(done)} rows of this spec; add --resume or choose another")
    stale = store.remove_stale()
    todo = [p for p in spec.points() if p.index not in done]
    t0 = time.perf_counter()
    tally = Tally()
    summary = {"spec": spec.name, "spec_hash": spec.hash, "task": spec.task, "points": len(spec)}
    summary |= {"already_done": len(done), "to_run": len(todo), "stale_parts_removed": stale, "out": str(out)}

    def take(rows: list[dict]) -> None:
        store.write(rows)
        tally.done += len(rows)
        tally.failed += sum(r["error"] is not None for r in rows)
        if on_rows is not None:
            on_rows(rows)

    bar = _bar(len(todo), progress)
    try:
        if workers == 0 and not scheduler and client is None:
            summary["engine"] = "sequential (this process)"
            summary["workers"] = 0
            cut = _cut(todo, spec, 1, batch_points)
            _run_here(spec, cut, take, bar, tally)
        else:
            with nullcontext(client) if client is not None else client_for(scheduler, workers) as c:
                n_workers = max(1, len(c.nthreads()))
                summary["engine"] = f"dask {'cluster ' + scheduler if scheduler else 'LocalCluster'}"
                summary["workers"] = n_workers
                cut = _cut(todo, spec, n_workers, batch_points)
                try:
                    _run_dask(c, spec, cut, take, bar, tally)
                except (OSError, CancelledError, FutureCancelled) as exc:
                    raise SchedulerError(
                        f"lost the Dask scheduler after {tally.done} of {len(todo)} points ({type(exc).__name__}); "
                        f"the rows so far are in {out}, --resume goes on from there"
                    ) from None
    except KeyboardInterrupt:
        raise StribeckError(
            f"interrupted after {tally.done} of {len(todo)} points; the rows so far are in {out}, "
            "--resume goes on from there"
        ) from None
    finally:
        bar.close()
    summary["tasks"] = len(cut)
    summary["batch_points"] = max((len(b) for b in cut), default=0)
    summary["written"] = tally.done
    summary["failed"] = tally.failed
    summary["wall_s"] = time.perf_counter() - t0
    return summary


def _cut(todo, spec, workers, batch_points):
    if batch_points:
        return [todo[i : i + batch_points] for i in range(0, len(todo), batch_points)]
    return batches(todo, point_cost_s(spec), workers)


def _run_here(spec: SweepSpec, cut: list[list[Point]], take, bar, tally: Tally) -> None:
    """The batches one after the other in this process (``--workers 0``)."""
    pin_threads(torch_too=spec.task != "track")
    for b in cut:
        tally.running = len(b)
        _show(bar, tally)
        take(run_batch(spec, b))
        _show(bar, tally)
        bar.update(len(b))


def _show(bar, tally: Tally) -> None:
    bar.set_postfix_str(f"done {tally.done}, running {tally.running}, failed {tally.failed}", refresh=False)


def _run_dask(client, spec: SweepSpec, cut: list[list[Point]], take, bar, tally: Tally) -> None:
    from distributed import wait

    futures = {}
    for b in cut:
        key = f"sweep-{spec.hash}-{b[0].index:08d}-{b[-1].index:08d}"
        futures[client.submit(run_batch, spec, b, key=key, pure=False)] = b
    pending = set(futures)
    last_poll = 0.0
    while pending:
        try:
            finished, pending = wait(pending, timeout=0.5, return_when="FIRST_COMPLETED")
        except TimeoutError:
            finished = set()
        for fut in finished:
            b = futures.pop(fut)
            if fut.status == "finished":
                rows = fut.result()
            else:  # the batch itself failed (e.g. its workers kept dying): its points are error rows
                exc = fut.exception()
                rows = _failed_rows(spec, b, f"{type(exc).__name__}: {exc}")
            take(rows)
            _show(bar, tally)
            bar.update(len(b))
            fut.release()
        now = time.monotonic()
        if now - last_poll > 0.5:
            last_poll = now
            tally.running = _running(client, futures)
            _show(bar, tally)
            bar.refresh()
    tally.running = 0
    _show(bar, tally)


def _running(client, futures: dict) -> int:
    """Points on a worker's threads now: the scheduler's ``processing`` holds what a worker has
    been given, queued or executing; a worker runs at most one batch per thread."""
    size = {f.key: len(b) for f, b in futures.items()}
    threads = client.nthreads()
    n = 0
    for worker, keys in client.processing().items():
        mine = [size[k] for k in keys if k in size]
        n += sum(sorted(mine, reverse=True)[: threads.get(worker, 1)])
    return n
