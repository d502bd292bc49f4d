"""Diagnosis jobs, one service for the API (``/api/diagnoses``) and the panel's Diagnose tab:
one job runs at a time, in a worker process of its own (:func:`stribeck.server.services.
diagnosis_worker.diagnose_file`), and up to MAX_WAITING wait. Each job's state lives behind one lock and is
handed out as copies; the result is the same JSON as ``stribeck diagnose --json``.
"""

from __future__ import annotations

import contextlib
import logging
import queue
import shutil
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from stribeck.core.errors import StribeckError
from stribeck.server.messages import PlotSeries

log = logging.getLogger("stribeck.diagnoses")

MAX_WAITING = 4
"""jobs that may wait while one runs"""
KEEP_DONE = 16
"""finished jobs kept (the oldest are dropped, with their reports)"""
KEEP_SERIES = 2
"""finished jobs whose plot series (:class:`~stribeck.server.messages.PlotSeries`, a quarter MB each)
are kept in memory"""


class QueueFullError(StribeckError):
    """too many diagnoses waiting"""


class CancelledError(Exception):
    """the job was cancelled while it ran"""


@dataclass
class Job:
    id: int
    recording: str
    path: Path
    state: str = "queued"
    """queued, running, done, failed, cancelled"""
    progress: float = 0.0
    """0 ... 1"""
    step: str = ""
    submitted_wall: float = field(default_factory=time.time)
    started_wall: float | None = None
    finished_wall: float | None = None
    result: dict | None = None
    error: str | None = None
    report_dir: Path | None = None
    series: PlotSeries | None = None
    worker_pid: int | None = None
    cancel: threading.Event = field(default_factory=threading.Event)

    def public(self) -> dict:
        end = self.finished_wall or time.time()
        return {
            "id": self.id,
            "recording": self.recording,
            "state": self.state,
            "progress": self.progress,
            "step": self.step,
            "error": self.error,
            "worker_pid": self.worker_pid,
            "wall_s": end - self.submitted_wall,
            "result": self.result,
            "report": sorted(p.name for p in self.report_dir.iterdir()) if self.report_dir else [],
        }


class Diagnoses:
    def __init__(self, timeout_s: float = 600.0) -> None:
        self._lock = threading.Lock()  # guards _jobs, _next and every Job's fields
        self._jobs: dict[int, Job] = {}
        self._next = 1
        self._queue: queue.Queue[Job | None] = queue.Queue()
        self._timeout_s = timeout_s
        self._thread = threading.Thread(target=self._run, name="stribeck-diagnoses", daemon=True)
        self._thread.start()

    # --- any thread ----------------------------------------------------------------------
    def submit(self, path: Path, name: str | None = None) -> dict:
        """Queue the diagnosis of ``path``; QueueFullError when MAX_WAITING already wait."""
        with self._lock:
            waiting = sum(j.state == "queued" for j in self._jobs.values())
            if waiting >= MAX_WAITING:
                raise QueueFullError(f"{waiting} diagnoses are waiting already (at most {MAX_WAITING}); try later")
            job = Job(self._next, name or Path(path).name, Path(path))
            self._jobs[job.id] = job
            self._next += 1
            self._drop_old()
            out = job.public()
        self._queue.put(job)
        return out

    def get(self, job_id: int) -> dict | None:
        with self._lock:
            job = self._jobs.get(job_id)
            return None if job is None else job.public()

    def latest(self) -> dict | None:
        with self._lock:
            return self._jobs[max(self._jobs)].public() if self._jobs else None

    def series(self, job_id: int) -> PlotSeries | None:
        """The finished job's plot series (the arrays are not copied: read only); None while it
        runs, for an unknown job, or once KEEP_SERIES later jobs have finished."""
        with self._lock:
            job = self._jobs.get(job_id)
            return None if job is None else job.series

    def report_file(self, job_id: int, name: str) -> Path | None:
        with self._lock:
            job = self._jobs.get(job_id)
            folder = None if job is None else job.report_dir
        if folder is None or "/" in name or "\\" in name or name.startswith("."):
            return None
        path = folder / name
        return path if path.is_file() and not path.is_symlink() else None

    def cancel(self, job_id: int) -> dict | None:
        """Cancel a queued or running job; forget a finished one. None if unknown."""
        with self._lock:
            job = self._jobs.get(job_id)
            if job is None:
                return None
            if job.state in ("queued", "running"):
                job.cancel.set()
                if job.state == "queued":
                    job.state, job.finished_wall = "cancelled", time.time()
                return job.public()
            del self._jobs[job_id]
            out = job.public()
        if job.report_dir is not None:
            shutil.rmtree(job.report_dir, ignore_errors=True)
        return out

    def shutdown(self) -> None:
        with self._lock:
            for job in self._jobs.values():
                job.cancel.set()
            dirs = [j.report_dir for j in self._jobs.values() if j.report_dir is not None]
        self._queue.put(None)
        self._thread.join(10)
        for d in dirs:
            shutil.rmtree(d, ignore_errors=True)

    def _drop_old(self) -> None:
        done = sorted(i for i, j in self._jobs.items() if j.state in ("done", "failed", "cancelled"))
        for i in done[: max(0, len(done) - KEEP_DONE)]:
            job = self._jobs.pop(i)
            if job.report_dir is not None:
                shutil.rmtree(job.report_dir, ignore_errors=True)

    # --- the worker thread ------------------------------------------------------------------
    def _run(self) -> None:
        while True:
            job = self._queue.get()
            if job is None:
                return
            with self._lock:
                if job.state != "queued":  # cancelled while it waited
                    continue
                job.state, job.started_wall, job.step = "running", time.time(), "starting its process"
            try:
                self._diagnose(job)
            except Exception:  # a job's failure must never stop the service
                log.exception("diagnosis job %s", job.id)

    def _diagnose(self, job: Job) -> None:
        from stribeck.server.services.diagnosis_worker import diagnose_file

        def progress(fraction: float, text: str) -> None:
            if job.cancel.is_set():
                raise CancelledError
            with self._lock:
                job.progress, job.step = max(job.progress, min(1.0, float(fraction))), text

        def started(pid: int) -> None:
            with self._lock:
                job.worker_pid = pid

        report = Path(tempfile.mkdtemp(prefix="stribeck-report-"))
        state, result, series, error = "failed", None, None, None
        try:
            done = diagnose_file(
                job.path,
                progress=progress,
                cancelled=job.cancel.is_set,
                timeout_s=self._timeout_s,
                report_dir=report,
                started=started,
            )
            state, result, series = "done", done.result, done.plot
        except CancelledError:
            state, error = "cancelled", "cancelled"
        except StribeckError as exc:
            error = str(exc)
        except RuntimeError as exc:
            state, error = ("cancelled", "cancelled") if job.cancel.is_set() else ("failed", str(exc))
        with self._lock:
            job.state, job.result, job.series, job.error = state, result, series, error
            with_series = sorted(i for i, j in self._jobs.items() if j.series is not None)
            for i in with_series[:-KEEP_SERIES]:
                self._jobs[i].series = None
            job.finished_wall = time.time()
            if state == "done":
                job.progress, job.step, job.report_dir = 1.0, "done", report
        if state != "done":
            with contextlib.suppress(OSError):
                shutil.rmtree(report)
