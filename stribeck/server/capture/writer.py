"""The capture writer: :class:`WriterProcess` (the engine's handle, on the server's side) and
:func:`writer_main` (the process itself), which owns the open files. A file is written as
``NAME.mcap.part`` and renamed when complete; the messages between them are the capture
writer's section of :mod:`stribeck.server.messages`.
"""

from __future__ import annotations

import errno
import logging
import multiprocessing as mp
import os
import queue
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from stribeck.core.proc import die_with_parent
from stribeck.core.recording.mcap_write import TraceWriter
from stribeck.core.recording.names import PARTIAL_SUFFIX
from stribeck.server.capture.recover import cause, recover_left, salvage
from stribeck.server.messages import (
    CaptureAbort,
    CaptureClose,
    CaptureEvent,
    CaptureFailed,
    CaptureOpen,
    CaptureParam,
    CaptureRecover,
    CaptureSamples,
    CaptureWritten,
    WriterItem,
    WriterStop,
)

log = logging.getLogger("stribeck.capture")

QUEUE_ITEMS = 4000
"""bounded hand-off: at 5 ms blocks, 20 s of samples may wait for the disk"""
LOOK_EVERY_S = 0.25
"""the writer checks this often that the folder of an open file still exists [s]"""
GET_TIMEOUT_S = 0.1
"""the writer waits this long for data before it reads the control queue again [s]"""


class WriterProcess:
    """The capture writer in a process of its own: encoding and writing ~10 us per sample must
    not compete with the loop thread for the interpreter lock (in a thread it throttled a
    max-speed loop to the writer's pace). Spawned when the server starts; it dies with the
    server (PR_SET_PDEATHSIG), leaving a partial file for recovery if that was a crash.

    A writer that died (killed, or a bug) is replaced by :meth:`restart` with fresh queues
    (a killed process may hold a queue's lock for good). Spawning takes a while, so a thread
    of its own does it, never the loop; it lives as long as this object, because
    PR_SET_PDEATHSIG ends the writer when the thread that started it ends."""

    def __init__(self) -> None:
        self._ctx = mp.get_context("spawn")
        self.process = None
        self.restarts = 0
        self._queues()
        self._want = threading.Event()
        self._ready = threading.Event()
        self._closed = False
        self._keeper = threading.Thread(target=self._keep, name="stribeck-writer-keeper", daemon=True)
        self._keeper.start()

    def _queues(self) -> None:
        self.data = self._ctx.Queue(maxsize=QUEUE_ITEMS)
        self.control = self._ctx.Queue()
        self.results = self._ctx.Queue()

    def _keep(self) -> None:
        while True:
            self._want.wait()
            self._want.clear()
            if self._closed:
                return
            try:
                proc = self._ctx.Process(
                    target=writer_main,
                    args=(self.data, self.control, self.results),
                    name="stribeck-capture-writer",
                    daemon=True,
                )
                proc.start()
                self.process = proc
            except Exception:  # no process now: the next capture asks again
                log.exception("cannot start the capture writer")
            self._ready.set()

    @property
    def started(self) -> bool:
        return self.process is not None

    def alive(self) -> bool:
        return self.process is not None and self.process.is_alive()

    def ensure_started(self, timeout_s: float = 30.0) -> None:
        """Start the writer if it is not running, and wait for it (not on the loop's time)."""
        if self.alive():
            return
        self._ready.clear()
        self._want.set()
        if not self._ready.wait(timeout_s) or not self.alive():
            raise RuntimeError("the capture writer did not start")

    def restart(self) -> None:
        """Replace a dead writer: fresh queues now, the process from the keeper thread (the
        loop does not wait; what it puts meanwhile waits in the new queues)."""
        old = (self.data, self.control, self.results)
        if self.process is not None and self.process.is_alive():
            self.process.kill()
        self.process = None
        self._queues()
        for q in old:
            q.close()
            q.cancel_join_thread()
        self.restarts += 1
        self._want.set()

    def stop(self, timeout_s: float = 10.0) -> None:
        if self.process is not None:
            self.control.put(WriterStop())
            self.process.join(timeout_s)
            if self.process.is_alive():
                self.process.terminate()
                self.process.join(2)
        self._closed = True  # only now: the keeper's end would end the writer (PR_SET_PDEATHSIG)
        self._want.set()
        for q in (self.data, self.control, self.results):
            q.close()
            q.cancel_join_thread()


@dataclass
class OpenFile:
    """A file the writer has open."""

    w: TraceWriter
    part: Path
    final: Path
    looked: float = 0.0
    """when the writer last checked that the folder is still there [s, monotonic]"""


class _Files:
    """The writer process's state: the open files by capture id, and the captures whose
    queued data is dropped (aborted, or failed on a write error). Every file it opens ends
    in exactly one result on ``results``."""

    def __init__(self, results) -> None:
        self.results = results
        self.open: dict[int, OpenFile] = {}
        self.aborted: set[int] = set()

    def fail(self, cid: int, exc: BaseException) -> None:
        f = self.open.pop(cid, None)
        self.aborted.add(cid)
        if f is not None:
            self.results.put(salvage(cid, f.w, f.part, f.final, exc))

    def close(self, cid: int, failed: str | None = None) -> None:
        """Finish and rename the file of ``cid``; ``failed`` (a reason) marks it failed."""
        f = self.open.get(cid)
        if f is None:
            return
        try:
            if failed:
                f.w.write_event(f.w.last_t_ns, "capture_failed", {"reason": failed})
            f.w.finish(close=False)
            os.replace(f.part, f.final)
        except OSError as exc:
            return self.fail(cid, exc)
        f.w.abandon()
        self.open.pop(cid)
        if failed:
            self.results.put(CaptureFailed(cid, failed, f.final.name, kept_samples=f.w.samples))
        else:
            self.results.put(CaptureWritten(cid, f.final.name))

    def read_control(self, control) -> bool:
        """Apply every control message waiting; False once told to stop."""
        while True:
            try:
                msg = control.get_nowait()
            except queue.Empty:
                return True
            match msg:
                case WriterStop():
                    return False
                case CaptureRecover(cid=cid, part=part, final=final, why=why):  # left open by a dead predecessor
                    self.results.put(recover_left(cid, part, final, why))
                case CaptureAbort(cid=cid, reason=reason):
                    self.aborted.add(cid)
                    self.close(cid, failed=reason)

    def write(self, msg: WriterItem) -> None:
        """Apply one data message; a disk error fails that capture, never the writer."""
        try:
            self._write(msg)
        except OSError as exc:
            if msg.cid in self.open:
                self.fail(msg.cid, exc)
            else:  # only an open fails with no file
                self.aborted.add(msg.cid)
                self.results.put(CaptureFailed(msg.cid, cause(exc, msg.final.parent)))
        except Exception as exc:
            log.exception("capture writer")
            self.fail(msg.cid, exc)

    def _write(self, msg: WriterItem) -> None:
        if isinstance(msg, CaptureOpen):
            self._open(msg)
            return
        f = self.open.get(msg.cid)
        if f is None or msg.cid in self.aborted:
            return
        match msg:
            case CaptureSamples(t_ns=t_ns, columns=columns):
                f.w.write_samples(t_ns, columns)
                self._look(f)
            case CaptureParam():
                f.w.write_param(msg.t_ns, msg.name, msg.old, msg.new, msg.who)
            case CaptureEvent():
                f.w.write_event(msg.t_ns, msg.kind, msg.detail)
            case CaptureClose():
                self.close(msg.cid)

    def _open(self, msg: CaptureOpen) -> None:
        self.aborted.discard(msg.cid)
        part = msg.final.with_name(msg.final.name + PARTIAL_SUFFIX)
        part.parent.mkdir(parents=True, exist_ok=True)
        w = TraceWriter(part, msg.signals, msg.metadata, msg.attachment, sample_rate_hz=msg.rate_hz)
        self.open[msg.cid] = OpenFile(w, part, msg.final)

    @staticmethod
    def _look(f: OpenFile) -> None:
        """Writes to a removed folder still succeed: look now and then that it is there."""
        if time.monotonic() - f.looked > LOOK_EVERY_S:
            f.looked = time.monotonic()
            if not f.part.parent.is_dir():
                raise FileNotFoundError(errno.ENOENT, "the folder was removed", str(f.part.parent))


def writer_main(data, control, results) -> None:
    """The writer process: owns the open files; takes items off ``data`` in order, after every
    message waiting on ``control``. Every capture it opens ends in exactly one result on
    ``results``: :class:`CaptureWritten` or :class:`CaptureFailed` (what was kept)."""
    die_with_parent()
    for sig in (signal.SIGINT, signal.SIGTERM):  # Ctrl-C or a stop of the group: the server stops us
        signal.signal(sig, signal.SIG_IGN)
    files = _Files(results)
    while files.read_control(control):
        try:
            msg = data.get(timeout=GET_TIMEOUT_S)
        except queue.Empty:
            continue
        files.write(msg)
    for cid in list(files.open):  # stopping: finish what is open, readable
        files.close(cid, failed="the server stopped during the capture")
