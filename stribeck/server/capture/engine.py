"""TRACE: triggered captures to MCAP, the engine.

:class:`CaptureEngine` runs on the loop thread: it watches each block for the triggers of
the armed captures, keeps a short history for the pre-trigger, decimates (interval means)
and hands samples to the writer process (:mod:`stribeck.server.capture.writer`) through a
bounded queue, never waiting: if the queue is full the capture fails at once with the count
of samples lost. The writer owns the files; a capture is written to ``NAME.mcap.part`` and
renamed when complete, and a partial file left by a crash is recovered on the next start
(:mod:`stribeck.server.capture.recover`).
"""

from __future__ import annotations

import logging
import queue
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from stribeck.core.recording.names import PARTIAL_SUFFIX
from stribeck.core.trace import Trace
from stribeck.server.capture.writer import WriterProcess
from stribeck.server.commands import CaptureRequest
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
    WriterResult,
)

log = logging.getLogger("stribeck.capture")

ITEM_SAMPLES = 1000
"""samples per queue item at most (a max-speed block holds 10 000): the queue's bound is
then a bound on memory too"""
HISTORY_S = 10.5
"""pre-trigger history kept by the engine [s] (pretrigger_s <= 10)"""
POLL_EVERY_S = 0.05
"""the engine reads the writer's answers and checks that it lives this often [s]"""
CLOSE_TIMEOUT_S = 10.0
"""a file the writer has not finished this long after its last sample fails the capture [s]"""
FINISHED = ("done", "failed", "cancelled")
"""the states a capture ends in"""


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
    closing_since: float | None = None
    partial: bool = False
    """a recording of it was cut short (kept readable)"""
    recovering: bool = False
    """failed (its writer died); the new writer's recovery of its file is awaited"""
    _json: tuple | None = field(default=None, repr=False, compare=False)

    def to_json(self) -> dict:
        """The capture as the state shows it: the same dict (do not mutate) until one of the
        fields it shows changes. The loop's snapshot lists every capture it keeps (up to 50
        finished ones) 100 times a second, and the loop's process sends the list only when it
        is not the one it sent before (``stribeck.server.loop.process``)."""
        key = (
            self.state,
            self.reason,
            len(self.recordings),
            self.done_count,
            self.sent,
            self.lost,
            self.partial,
            self.trigger_s,
        )
        if self._json is None or self._json[0] != key:
            self._json = (key, self._doc())
        return self._json[1]

    def _doc(self) -> dict:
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
            "partial": self.partial,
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
        self._snapshot: list[dict] | None = None
        self._next_id = 1
        self._history: deque[Trace] = deque()
        self._history_n = 0  # samples in _history (a running count: summing 2000 blocks each block cost the loop)
        self._prev_values: dict[str, float] = {}
        self._polled = 0.0
        self.writer = WriterProcess()

    # --- commands (loop thread) --------------------------------------------------------
    def arm(self, req: CaptureRequest) -> int:
        if not self.writer.alive():  # died since: a new one (started off the loop's time)
            self.writer.restart()
        cid = self._next_id
        self._next_id += 1
        c = Capture(cid, req, self.dt)
        d = req.decimation
        c.total = max(d, round(req.length_s / self.dt / d) * d)
        self.captures[cid] = c
        old = [k for k, v in self.captures.items() if v.state in FINISHED]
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
        now = time.monotonic()
        if now - self._polled >= POLL_EVERY_S:
            self._polled = now
            self._poll_results()
            self._check_writer(now)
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
        if not self._put(c, CaptureOpen(c.id, self.folder / name, names, metadata, attachment, rate)):
            return
        c.state = "triggered"
        t_ns = round(c.trigger_s * 1e9)
        self._put(c, CaptureEvent(c.id, t_ns, "trigger", {"trigger": c.req.trigger.model_dump(), "file": name}))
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
        t_ns = np.round(full["t"] * 1e9).astype(np.int64)
        for i in range(0, len(full), ITEM_SAMPLES):  # the queue is bounded in items: keep them small
            cols = {k: full[k][i : i + ITEM_SAMPLES] for k in names}
            if not self._put(c, CaptureSamples(c.id, t_ns[i : i + ITEM_SAMPLES], cols), pending=len(full) - i):
                return
        if c.sent >= c.total:
            c.state, c.closing_since = "closing", time.monotonic()
            self._put(c, CaptureClose(c.id))

    def _forward_events(self, c: Capture, events: list[dict]) -> None:
        for e in events:
            t_ns = round(e["t_s"] * 1e9)
            if e["kind"] == "params":
                for ch in e.get("changes", []):
                    self._put(c, CaptureParam(c.id, t_ns, ch["name"], ch["old"], ch["new"], e.get("who", "")))
            else:
                detail = {k: v for k, v in e.items() if k not in ("t_s", "kind")}
                self._put(c, CaptureEvent(c.id, t_ns, e["kind"], detail))

    def _put(self, c: Capture, item: WriterItem, pending: int = 0) -> bool:
        """Queue ``item``; ``pending`` is the samples of this block not yet queued, ``item``'s among them."""
        try:
            self.writer.data.put_nowait(item)
            return True
        except queue.Full:
            lost = (c.total - c.sent) // c.req.decimation + pending
            self._fail(c, f"the writer could not keep up: {lost} samples lost", lost=lost)
            return False

    def _fail(self, c: Capture, reason: str, state: str = "failed", lost: int = 0) -> None:
        c.state, c.reason, c.lost = state, reason, lost
        self.writer.control.put(CaptureAbort(c.id, reason))  # the writer closes the file readable, marked failed

    def _poll_results(self) -> None:
        while self.writer.started:
            try:
                r: WriterResult = self.writer.results.get_nowait()
            except (queue.Empty, OSError, EOFError, ValueError):
                return
            c = self.captures.get(r.cid)
            if c is None:
                continue
            if r.recording and r.recording not in c.recordings:
                c.recordings.append(r.recording)
            match r:
                case CaptureWritten():
                    self._written(c)
                case CaptureFailed():
                    self._failed(c, r)

    @staticmethod
    def _written(c: Capture) -> None:
        c.done_count += 1
        if c.state == "closing" or (c.state == "failed" and c.reason and "did not finish" in c.reason):
            c.state, c.reason = ("armed" if c.done_count < c.req.repeat else "done"), None

    @staticmethod
    def _failed(c: Capture, r: CaptureFailed) -> None:
        per_file = c.total // c.req.decimation
        c.partial = c.partial or bool(r.recording)
        if c.state in ("failed", "cancelled") and c.reason and not c.recovering:  # the engine ended it and said why
            return
        c.recovering = False
        c.lost = per_file - int(r.kept_samples or 0)
        why = r.reason or "the writer failed"
        if r.recording:
            length = per_file * c.dt * c.req.decimation
            kept = f"{r.kept_s:.1f} s of {length:.1f} s written; kept as {r.recording}"
            if r.folder_made_again:
                kept += " (the folder was made again)"
        else:
            kept = f"left: {r.left or 'nothing'}"
        c.state, c.reason = "failed", f"{why}: {kept}"

    def _check_writer(self, now: float) -> None:
        """A dead writer (killed, crashed) is replaced, and the files it had open are recovered
        by the new one; a file not finished CLOSE_TIMEOUT_S after its last sample fails."""
        active = [c for c in self.captures.values() if c.state in ("triggered", "writing", "closing")]
        if active and self.writer.started and not self.writer.alive():
            code = self.writer.process.exitcode
            self.writer.restart()
            log.error("the capture writer died (exit code %s); restarted", code)
            why = f"the capture writer died (exit code {code}; a new one was started)"
            for c in active:  # failed at once; what the new writer recovers is added when it answers
                final = self.folder / c.current
                self.writer.control.put(CaptureRecover(c.id, final.with_name(final.name + PARTIAL_SUFFIX), final, why))
                c.state, c.reason, c.recovering = "failed", f"{why}: recovering what it wrote", True
                c.lost = c.total // c.req.decimation  # until the recovery says what it kept
            return
        for c in active:
            if c.state == "closing" and c.closing_since is not None and now - c.closing_since > CLOSE_TIMEOUT_S:
                c.state = "failed"
                c.reason = (
                    f"the writer did not finish {c.current} within {CLOSE_TIMEOUT_S:g} s; "
                    f"{c.current}{PARTIAL_SUFFIX} is recovered at the next start"
                )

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
        # names handed out here too: the writer makes a file only when it gets to it, and two
        # captures started in the same second were given one name (the second overwrote the first)
        taken = {n for x in self.captures.values() for n in (*x.recordings, x.current) if n}
        while name in taken or (self.folder / name).exists() or (self.folder / (name + PARTIAL_SUFFIX)).exists():
            k += 1
            name = f"{base}-{k}.mcap"
        return name

    def snapshot(self) -> list[dict]:
        """Every capture's :meth:`Capture.to_json`: the same list as the last call's while none
        of them changed."""
        out = [c.to_json() for c in self.captures.values()]
        last = self._snapshot
        if last is not None and len(last) == len(out) and all(a is b for a, b in zip(out, last, strict=True)):
            return last
        self._snapshot = out
        return out
