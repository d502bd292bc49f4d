"""Sweeps from the panel: one at a time, on a Dask ``LocalCluster`` of worker processes that
this server starts for the sweep and closes after it (:func:`stribeck.core.sweep.engine.run_sweep`).
The workers run at nice WORKER_NICE, below the server's threads; the loop, in the real-time
class, is above both. The job's state lives behind one lock and is handed out as copies.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from stribeck.core.errors import StribeckError

log = logging.getLogger("stribeck.sweeps")

WORKER_NICE = 10
"""the sweep's worker processes run at this nice value (all their threads)"""
MAX_WORKERS = 2
"""worker processes a sweep from the panel may ask for"""


class SweepBusyError(StribeckError):
    """a sweep runs already"""


@dataclass
class SweepJob:
    id: int
    example: str
    workers: int
    out: Path
    figure: Path
    state: str = "starting"
    """starting (the cluster), running, done, failed"""
    total: int = 0
    done: int = 0
    failed: int = 0
    started_wall: float = field(default_factory=time.time)
    finished_wall: float | None = None
    error: str | None = None
    best: dict | None = None
    """the best point: its swept values and its score"""
    paths: tuple[str, ...] = ()
    worker_nice: dict = field(default_factory=dict)
    """worker pid -> the nice value its threads got"""

    def public(self) -> dict:
        end = self.finished_wall or time.time()
        wall = end - self.started_wall
        rate = self.done / wall if self.done and wall > 0 else 0.0
        left = self.total - self.done
        return {
            "id": self.id,
            "example": self.example,
            "workers": self.workers,
            "state": self.state,
            "total": self.total,
            "done": self.done,
            "failed": self.failed,
            "running": min(self.workers, left) if self.state == "running" else 0,
            "eta_s": left / rate if rate > 0 and self.state == "running" else None,
            "wall_s": wall,
            "error": self.error,
            "best": self.best,
            "paths": list(self.paths),
            "out": str(self.out),
            "figure": str(self.figure) if self.state == "done" and self.figure.is_file() else None,
            "worker_nice": dict(self.worker_nice),
        }


def renice(pid: int, nice: int) -> int:
    """Put every thread of process ``pid`` at ``nice`` (Linux keeps nice per thread, and a
    thread started later inherits its starter's); a thread started during a pass is caught by
    the next one. Returns the threads seen."""
    seen: set[int] = set()
    for _ in range(3):
        new = 0
        for t in Path(f"/proc/{pid}/task").glob("*"):
            try:
                tid = int(t.name)
                if os.getpriority(os.PRIO_PROCESS, tid) != nice:
                    os.setpriority(os.PRIO_PROCESS, tid, nice)
                    new += 1
                seen.add(tid)
            except (OSError, ValueError):  # gone meanwhile
                continue
        if not new:
            break
    return len(seen)


class SweepJobs:
    """The panel's sweeps; results go to ``folder`` (a Parquet dataset and its heat map each)."""

    def __init__(self, folder: Path) -> None:
        self.folder = Path(folder)
        self._lock = threading.Lock()  # guards _job, _next and the job's fields
        self._job: SweepJob | None = None
        self._next = 0
        self._thread: threading.Thread | None = None

    def submit(self, example: str, workers: int = MAX_WORKERS) -> dict:
        """Start the example sweep ``example``; SweepBusyError while one runs."""
        from stribeck.core.sweep.spec import example_text, parse_spec

        if not 1 <= workers <= MAX_WORKERS:
            raise StribeckError(f"workers must be 1 to {MAX_WORKERS}, got {workers}")
        spec = parse_spec(example_text(example), source=example)  # an unknown name: ParameterError
        with self._lock:
            if self._job is not None and self._job.state in ("starting", "running"):
                raise SweepBusyError(f"sweep {self._job.example} runs already ({self._job.done} of {self._job.total})")
            self._next += 1
            stamp = time.strftime("%Y%m%d-%H%M%S")
            out = self.folder / f"{example}-{stamp}-{self._next}.parquet"
            job = SweepJob(self._next, example, workers, out, out.with_suffix(".png"), total=len(spec))
            job.paths = tuple(spec.paths)
            self._job = job
        self._thread = threading.Thread(target=self._run, args=(job, spec), name="stribeck-sweep", daemon=True)
        self._thread.start()
        return job.public()

    def latest(self) -> dict | None:
        with self._lock:
            return self._job.public() if self._job else None

    def _run(self, job: SweepJob, spec) -> None:
        from stribeck.core.sweep.engine import client_for, run_sweep
        from stribeck.core.sweep.plot import sweep_plot
        from stribeck.core.sweep.report import SCORE, dataset_summary

        def took(rows: list[dict]) -> None:
            with self._lock:
                job.done += len(rows)
                job.failed += sum(r["error"] is not None for r in rows)

        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            with client_for(None, job.workers) as client:
                pids = client.run(os.getpid)
                with self._lock:
                    job.worker_nice = {int(p): WORKER_NICE for p in pids.values() if renice(int(p), WORKER_NICE)}
                    job.state = "running"
                run_sweep(spec, str(job.out), client=client, progress=False, on_rows=took)
            summary = dataset_summary(spec, str(job.out))
            x, y = [*spec.paths, None, None][:2]
            if x is not None:
                sweep_plot(str(job.out), x, y, SCORE[spec.task], job.figure)
            with self._lock:
                job.best = summary.get("best")
                job.state = "done"
        except Exception as exc:  # a sweep that fails says why; the server goes on
            log.exception("sweep %s failed", job.example)
            with self._lock:
                job.state = "failed"
                job.error = f"{type(exc).__name__}: {exc}"
        finally:
            with self._lock:
                job.finished_wall = time.time()

    def shutdown(self, timeout_s: float = 10.0) -> None:
        if self._thread is not None:
            self._thread.join(timeout_s)
