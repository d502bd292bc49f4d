"""TRACE: triggered captures to MCAP.

:class:`CaptureEngine` runs on the loop thread: it watches each block for the triggers of
the armed captures, keeps a short history for the pre-trigger, decimates (interval means)
and hands samples to the :class:`WriterProcess` (:func:`writer_main`, a process of its own)
through a bounded queue, never waiting: if the queue is full the capture fails at once with
the count of samples lost. The writer owns the files; a capture is written to
``NAME.mcap.part`` and renamed when complete, and a partial file left by a crash is recovered
on the next start (:func:`recover_partials`).
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
import queue
import signal
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from core.errors import StribeckError
from core.recording.mcap_io import TraceWriter, recover
from core.recording.names import PARTIAL_SUFFIX
from core.trace import Trace
from server.commands import CaptureRequest

log = logging.getLogger("stribeck.capture")

QUEUE_ITEMS = 4000
"""bounded hand-off: at 5 ms blocks, 20 s of samples may wait for the disk"""
HISTORY_S = 10.5
"""pre-trigger history kept by the engine [s] (pretrigger_s <= 10)"""


@dataclass
class Capture:
    """One armed capture (loop thread only)."""

    id: int
    req: CaptureRequest
    dt: float
    state: str = "armed"
    reason: str | None = None
    recordings: list[str] = field(default_factory=list)
    done_count: int = 0
    file_index: int = 0
    total: int = 0
    """samples per file at the full rate"""
    sent: int = 0
    written: int = 0
    lost: int = 0
    trigger_s: float | None = None
    carry: Trace | None = None
    current: str | None = None

    def to_json(self) -> dict:
        d = self.req.decimation
        return {
            "id": self.id,
            "state": self.state,
            "reason": self.reason,
            "label": self.req.label,
            "recording": self.recordings[-1] if self.recordings else None,
            "recordings": list(self.recordings),
            "files_done": self.done_count,
            "repeat": self.req.repeat,
            "samples_per_file": self.total // d,
            "samples_sent": self.sent // d,
            "samples_lost": self.lost,
            "trigger_s": self.trigger_s,
            "settings": self.req.model_dump(),
        }


def _crossing(prev: float | None, v: np.ndarray, level: float, edge: str) -> int | None:
    """Index of the first sample at or past ``level`` coming from the other side."""
    x = np.concatenate([[v[0] if prev is None else prev], v])
    above = x >= level
    rising = ~above[:-1] & above[1:]
    falling = above[:-1] & ~above[1:]
    hit = rising if edge == "rising" else falling if edge == "falling" else rising | falling
    idx = np.flatnonzero(hit)
    return int(idx[0]) if idx.size else None


def _decimate(tr: Trace, names: list[str], d: int) -> tuple[Trace, Trace | None]:
    """Means of each group of ``d`` samples (stamped at the group's first sample) and the
    incomplete rest, carried to the next block."""
    n = len(tr) // d * d
    if d == 1:
        return tr, None
    full = Trace({"t": tr["t"][:n:d], **{k: tr[k][:n].reshape(-1, d).mean(axis=1) for k in names}})
    rest = Trace({k: tr[k][n:] for k in ["t", *names]}) if n < len(tr) else None
    return full, rest


class CaptureEngine:
    def __init__(self, folder: Path, dt: float) -> None:
        self.folder = Path(folder)
        self.dt = dt
        self.captures: dict[int, Capture] = {}
        self._next_id = 1
        self._history: deque[Trace] = deque()
        self._history_n = 0  # samples in _history (a running count: summing 2000 blocks each block cost the loop)
        self._prev_values: dict[str, float] = {}
        self.writer = WriterProcess()

    # --- commands (loop thread) --------------------------------------------------------
    def arm(self, req: CaptureRequest) -> int:
        try:
            self.writer.ensure_started()
        except (OSError, RuntimeError) as exc:
            raise StribeckError(f"cannot start the capture writer: {exc}") from None
        cid = self._next_id
        self._next_id += 1
        c = Capture(cid, req, self.dt)
        d = req.decimation
        c.total = max(d, round(req.length_s / self.dt / d) * d)
        self.captures[cid] = c
        old = [k for k, v in self.captures.items() if v.state in ("done", "failed", "cancelled")]
        for k in old[:-50]:  # keep the last 50 finished ones in the state
            del self.captures[k]
        return cid

    def cancel(self, cid: int) -> None:
        c = self.captures.get(cid)
        if c is None:
            raise KeyError(cid)
        if c.state in ("triggered", "writing"):
            self._fail(c, "cancelled by the user", state="cancelled")
        elif c.state == "armed":
            c.state = "cancelled"

    # --- per block (loop thread) ---------------------------------------------------------
    def on_block(self, tr: Trace, meta, mode_to: str | None, cycle_starts: list[int], events: list[dict]) -> None:
        self._poll_results()
        for c in list(self.captures.values()):
            if c.state == "triggered":  # shown for the block it triggered in
                c.state = "writing"
            if c.state == "writing":
                self._forward_events(c, events)
                self._feed(c, tr, 0)
            elif c.state == "armed":
                j = self._trigger(c, tr, mode_to, cycle_starts)
                if j is not None:
                    self._start(c, tr, j, meta)
        self._remember(tr)

    def _trigger(self, c: Capture, tr: Trace, mode_to, cycle_starts) -> int | None:
        t = c.req.trigger
        if t.kind == "immediate":
            return 0
        if t.kind == "mode":
            return 0 if mode_to == t.to else None
        if t.kind == "cycle":
            return cycle_starts[0] if cycle_starts else None
        return _crossing(self._prev_values.get(t.signal), tr[t.signal], t.level, t.edge)

    def _start(self, c: Capture, tr: Trace, j: int, meta) -> None:
        c.file_index += 1
        c.trigger_s = float(tr["t"][j])
        c.sent = c.written = 0
        c.carry = None
        name = self._name(c)
        c.current = name
        names = list(c.req.signals)
        metadata, attachment = meta(c)
        rate = 1.0 / (self.dt * c.req.decimation)
        if not self._put(c, ("open", c.id, self.folder / name, names, metadata, attachment, rate)):
            return
        c.state = "triggered"
        t_ns = round(c.trigger_s * 1e9)
        self._put(c, ("event", c.id, t_ns, "trigger", {"trigger": c.req.trigger.model_dump(), "file": name}))
        pre = round(c.req.pretrigger_s / self.dt)
        if pre:  # from the history and from this block up to the trigger sample
            past = Trace.concat([*self._history, tr])
            self._feed(c, past.window(c.trigger_s - (pre + 0.5) * self.dt, c.trigger_s - 0.5 * self.dt), 0)
        self._feed(c, tr, j)

    def _feed(self, c: Capture, tr: Trace, j: int) -> None:
        names = list(c.req.signals)
        n = min(len(tr) - j, c.total - c.sent)
        if n <= 0 or c.state not in ("triggered", "writing"):
            return
        part = Trace({k: tr[k][j : j + n] for k in ["t", *names]})
        if c.carry is not None:
            part = Trace.concat([c.carry, part])
        full, c.carry = _decimate(part, names, c.req.decimation)
        c.sent += n
        if len(full) and not self._put(
            c, ("samples", c.id, np.round(full["t"] * 1e9).astype(np.int64), {k: full[k] for k in names})
        ):
            return
        if c.sent >= c.total:
            c.state = "closing"
            self._put(c, ("close", c.id))

    def _forward_events(self, c: Capture, events: list[dict]) -> None:
        for e in events:
            t_ns = round(e["t_s"] * 1e9)
            if e["kind"] == "params":
                for ch in e.get("changes", []):
                    self._put(c, ("param", c.id, t_ns, ch["name"], ch["old"], ch["new"], e.get("who", "")))
            else:
                self._put(c, ("event", c.id, t_ns, e["kind"], {k: v for k, v in e.items() if k not in ("t_s", "kind")}))

    def _put(self, c: Capture, item) -> bool:
        try:
            self.writer.data.put_nowait(item)
            return True
        except queue.Full:
            lost = (c.total - c.sent) // c.req.decimation + (len(item[3]) if item[0] == "samples" else 0)
            self._fail(c, f"the writer could not keep up: {lost} samples lost", lost=lost)
            return False

    def _fail(self, c: Capture, reason: str, state: str = "failed", lost: int = 0) -> None:
        c.state, c.reason, c.lost = state, reason, lost
        self.writer.control.put(("abort", c.id, reason))  # the writer closes the file readable, marked failed

    def _poll_results(self) -> None:
        while True:
            if not self.writer.started:
                return
            try:
                cid, what, detail = self.writer.results.get_nowait()
            except queue.Empty:
                return
            c = self.captures.get(cid)
            if c is None:
                continue
            if what == "done":
                c.recordings.append(detail)
                c.done_count += 1
                if c.state == "closing":
                    c.state = "armed" if c.done_count < c.req.repeat else "done"
            elif what == "failed":
                if detail not in c.recordings and detail:
                    c.recordings.append(detail)
                if c.state not in ("failed", "cancelled"):
                    c.state, c.reason = "failed", "the writer failed"

    def _remember(self, tr: Trace) -> None:
        self._history.append(tr)
        self._history_n += len(tr)
        while self._history and self._history_n - len(self._history[0]) >= HISTORY_S / self.dt:
            self._history_n -= len(self._history.popleft())
        self._prev_values = {k: float(v[-1]) for k, v in tr.signals.items()}

    def _name(self, c: Capture) -> str:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        label = c.req.label or "capture"
        base = f"{stamp}_{label}" + (f"_{c.file_index}" if c.req.repeat > 1 else "")
        name, k = f"{base}.mcap", 1
        while (self.folder / name).exists() or (self.folder / (name + PARTIAL_SUFFIX)).exists():
            k += 1
            name = f"{base}-{k}.mcap"
        return name

    def snapshot(self) -> list[dict]:
        return [c.to_json() for c in self.captures.values()]


class WriterProcess:
    """The capture writer in a process of its own: encoding and writing ~10 us per sample must
    not compete with the loop thread for the interpreter lock (in a thread it throttled a
    max-speed loop to the writer's pace). Spawned when the server starts; it dies with the
    server (PR_SET_PDEATHSIG), leaving a partial file for recovery if that was a crash."""

    def __init__(self) -> None:
        self._ctx = mp.get_context("spawn")
        self.data = self._ctx.Queue(maxsize=QUEUE_ITEMS)
        self.control = self._ctx.Queue()
        self.results = self._ctx.Queue()
        self.process = None

    @property
    def started(self) -> bool:
        return self.process is not None

    def ensure_started(self) -> None:
        if self.process is None or not self.process.is_alive():
            self.process = self._ctx.Process(
                target=writer_main,
                args=(self.data, self.control, self.results),
                name="stribeck-capture-writer",
                daemon=True,
            )
            self.process.start()

    def stop(self, timeout_s: float = 10.0) -> None:
        if self.process is None:
            return
        self.control.put(("stop",))
        self.process.join(timeout_s)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(2)
        for q in (self.data, self.control, self.results):
            q.close()
            q.cancel_join_thread()


def _die_with_parent() -> None:
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except OSError:  # not Linux: the writer then outlives a killed server until its queue breaks
        pass


def writer_main(data, control, results) -> None:
    """The writer process: owns the open files; takes items off ``data`` in order."""
    _die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C goes to the server, which stops us
    files: dict[int, tuple[TraceWriter, Path]] = {}
    aborted: set[int] = set()

    def close(cid: int, failed: str | None = None) -> None:
        entry = files.pop(cid, None)
        if entry is None:
            return
        w, final = entry
        if failed:
            w.write_event(w.last_t_ns, "capture_failed", {"reason": failed})
        w.finish()
        os.replace(w.path, final)
        results.put((cid, "failed" if failed else "done", final.name))

    running = True
    while running:
        while True:
            try:
                msg = control.get_nowait()
            except queue.Empty:
                break
            if msg[0] == "stop":
                running = False
                break
            aborted.add(msg[1])
            close(msg[1], failed=msg[2])
        if not running:
            break
        try:
            item = data.get(timeout=0.1)
        except queue.Empty:
            continue
        kind, cid = item[0], item[1]
        try:
            if kind == "open":
                aborted.discard(cid)
                _, _, final, names, metadata, attachment, rate = item
                part = final.with_name(final.name + PARTIAL_SUFFIX)
                part.parent.mkdir(parents=True, exist_ok=True)
                files[cid] = (TraceWriter(part, names, metadata, attachment, sample_rate_hz=rate), final)
            elif cid in aborted or cid not in files:
                continue
            elif kind == "samples":
                files[cid][0].write_samples(item[2], item[3])
            elif kind == "param":
                files[cid][0].write_param(*item[2:])
            elif kind == "event":
                files[cid][0].write_event(*item[2:])
            elif kind == "close":
                close(cid)
        except Exception as exc:  # a disk error fails that capture, never the writer
            log.exception("capture writer")
            aborted.add(cid)
            close(cid, failed=f"write error: {exc}")
    for cid in list(files):  # stopping: finish what is open, readable
        close(cid, failed="the server stopped during the capture")


def recover_partials(folder: Path) -> list[str]:
    """Turn every ``*.mcap.part`` left by a crash into a readable ``*.mcap`` (marked recovered)."""
    out = []
    for part in sorted(Path(folder).glob(f"*.mcap{PARTIAL_SUFFIX}")):
        final = part.with_name(part.name[: -len(PARTIAL_SUFFIX)])
        try:
            kept = recover(part, final)
            part.unlink()
            out.append(final.name)
            log.warning("recovered %s: %d samples", final.name, kept)
        except Exception:  # a file we cannot read at all stays where it is, for a human
            log.exception("could not recover %s", part)
    return out
