"""The loop in a process of its own, as dSPACE ran it on its board and COCKPIT on the host.

In one process the loop thread shares the interpreter lock with uvicorn, viser and the panel's
sync thread (with three browsers and the loop in the real-time class, that lock alone still
made p99 1.1 ms and max 4.8 ms; here 0.24 and 3.6: see the README's server section). Here a
child process (spawned) runs the same :class:`LoopThread`, and the server sees it through the
same two doors as before:

- :meth:`LoopProcess.submit` puts a validated command on a pipe to the child and returns a
  future, resolved when the child's answer comes back;
- a reader thread turns what the child sends into :class:`~stribeck.server.hub.Hub` calls in this
  process (blocks with the latest state, finished results, command answers), so consumers
  read the hub exactly as they did.

The child never waits for this process: its loop thread puts each block on a local queue and
goes on; a sender thread batches the queue into one pipe message at most every SEND_EVERY_S.
If this process stops reading, the child drops blocks for display (counted in the state as
``blocks_not_shown``), never commands' answers, and the loop keeps its time. Captures are
written from the child (its writer process is the child's child), so they hold every sample.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import logging
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
from collections import deque
from pathlib import Path

from stribeck.core.params import NOMINAL_RIG
from stribeck.core.proc import die_with_parent
from stribeck.core.trace import Trace
from stribeck.server.hub import Hub
from stribeck.server.live import LiveSettings
from stribeck.server.loop_thread import CommandError, LoopThread
from stribeck.server.procstat import RT_PRIORITY_HELPERS, freeze_after_full_collections, name_thread, set_realtime

log = logging.getLogger("stribeck.loop")

SEND_EVERY_S = 0.002
"""the child's sender sends at most this often [s]: at x1 about every block, at max speed a
batch (the loop steps a block in well under a millisecond then)"""
MAX_QUEUED_BLOCKS = 64
"""blocks waiting in the child for the pipe; beyond this, blocks are dropped for display"""
MAX_SAMPLES_PER_SEND = 2000
"""samples per pipe message at most (at x1 a block holds 50, at x10 500)"""
MAX_SAMPLES_PER_S = 200_000
"""samples a second that leave the loop's process at most, whatever its speed: x10 sends
100 000. At max speed the sender waits after each message for its share; at 1 M a second
(500 messages of 2000) the server's CPU at max speed was 91 ms/s, at 200 000 58-70 ms/s"""


class _ChildHub:
    """What the loop thread sees as its hub, in the child: each call becomes an item on a
    local queue (never blocks); the sender thread ships them in order."""

    def __init__(self) -> None:
        self.items: deque = deque()
        self.wake = threading.Event()
        self.answered = threading.Event()
        """set with each command's answer: it ends the sender's rate wait (an answer arrives just
        after the block that applied it, which the sender has often shipped alone already)"""
        self.lateness: deque[tuple[float, float]] = deque()
        """each block's lateness and the steal during it [s], shipped with the next message (never
        dropped)"""
        self.blocks_dropped = 0
        """blocks never shown in this process's consumers [count] (the loop thread counts those it
        drops, the sender those it leaves out of a message; each under the interpreter lock)"""

    def publish(self, trace: Trace, state: dict) -> int:
        if len(self.items) >= MAX_QUEUED_BLOCKS:
            self.blocks_dropped += 1
            return 0
        self.items.append(("block", trace, state))
        self.wake.set()
        return 0

    def notify_command(self) -> None:  # the parent notifies its own listeners on each answer
        pass

    def record_lateness(self, late_s, steal_s) -> None:
        self.lateness.extend(zip(late_s, steal_s, strict=True))

    def set_artifact(self, name: str, value) -> None:
        self.items.append(("artifact", name, value))
        self.wake.set()

    def answer(self, cid: int, ok: bool, value) -> None:
        self.items.append(("answer", cid, ok, value))
        self.wake.set()
        self.answered.set()


SLOW_STATE = ("captures", "cycle_rms_history_rps")
"""state members the loop's snapshot keeps as the same object while they do not change (up to 50
captures, 200 cycles: 30 kB pickled, 100 times a second, where the rest of the state is 4 kB)"""


def _slim(state: dict, sent: dict) -> dict:
    """``state`` without the SLOW_STATE members that are the very objects sent last time: their
    names go in ``"_same"``, and the parent takes them from the state it holds."""
    same = [k for k in SLOW_STATE if k in state and k in sent and state[k] is sent[k]]
    sent.update({k: state[k] for k in SLOW_STATE if k in state})
    if not same:
        return state
    return {**{k: v for k, v in state.items() if k not in same}, "_same": same}


def _send_loop(hub: _ChildHub, out, stop: threading.Event) -> None:
    """The child's sender: drain the queue, merge consecutive blocks into one trace, send."""
    name_thread("stribeck-send")
    last_state = None
    sent: dict = {}  # the SLOW_STATE members last sent
    while not stop.is_set():
        hub.wake.wait(0.1)
        hub.wake.clear()
        hub.answered.clear()
        msg: list = []
        blocks: list[Trace] = []
        state = None
        while hub.items:
            item = hub.items.popleft()
            if item[0] == "block":
                blocks.append(item[1])
                state = item[2]
                continue
            if blocks:  # keep order: a command's answer comes after the block that applied it
                msg.append(_merged(hub, blocks, state, state is not last_state, sent))
                last_state, blocks = state, []
            msg.append(item)
        if blocks:
            msg.append(_merged(hub, blocks, state, state is not last_state, sent))
            last_state = state
        late = [hub.lateness.popleft() for _ in range(len(hub.lateness))]
        if late:
            msg.append(("lateness", [a for a, _ in late], [b for _, b in late]))
        if msg:
            try:
                out.send(msg)
            except (BrokenPipeError, EOFError, OSError):  # the server is gone
                return
        samples = sum(len(item[1]) for item in msg if item[0] == "block")
        hub.answered.wait(max(SEND_EVERY_S, samples / MAX_SAMPLES_PER_S))


def _merged(hub: _ChildHub, blocks: list[Trace], state: dict, new_state: bool, sent: dict):
    """One trace of the newest MAX_SAMPLES_PER_SEND samples of ``blocks`` (all of them at
    x1 and x10; at max speed, where a block holds 10 000 samples of simulated time that
    passes in a millisecond, the display gets the newest part of each batch)."""
    n, keep = 0, []
    for tr in reversed(blocks):
        keep.append(tr)
        n += len(tr)
        if n >= MAX_SAMPLES_PER_SEND:
            break
    tr = keep[0] if len(keep) == 1 else Trace.concat(keep[::-1])
    if len(tr) > MAX_SAMPLES_PER_SEND:
        tr = Trace({k: v[-MAX_SAMPLES_PER_SEND:] for k, v in tr.signals.items()}, tr.meta)
    hub.blocks_dropped += len(blocks) - len(keep)
    return ("block", tr, _slim(state, sent) if new_state else None, hub.blocks_dropped)


def loop_main(commands, out, settings: LiveSettings, recordings: Path, parent_pid: int) -> None:
    """The child process: a LoopThread, a command reader (this thread) and a sender thread."""
    die_with_parent()
    name_thread("stribeck-cmds")
    for sig in (signal.SIGINT, signal.SIGTERM):  # Ctrl-C or a stop of the group: the server stops us,
        signal.signal(sig, signal.SIG_IGN)  # after its last answers (and we die with it regardless)
    sys.setswitchinterval(0.0005)
    hub = _ChildHub()
    freeze_after_full_collections()
    lt = LoopThread(hub, settings, recordings=recordings)
    lt.capture.writer.ensure_started()  # before the class below: the writer runs as a normal process
    helpers = set_realtime(RT_PRIORITY_HELPERS)  # this thread and the sender; the loop raises itself when paced
    lt.extra_state = {"loop_process": {"pid": os.getpid(), "helpers": helpers}}
    stop = threading.Event()
    sender = threading.Thread(target=_send_loop, args=(hub, out, stop), name="stribeck-loop-sender", daemon=True)
    sender.start()
    lt.start()
    try:
        while True:
            try:
                item = commands.recv()
            except (EOFError, OSError):  # the server closed the pipe or died
                break
            if item[0] == "stop":
                break
            _, cid, command, source = item

            def done(fut: cf.Future, cid=cid) -> None:
                exc = fut.exception()
                hub.answer(cid, exc is None, fut.result() if exc is None else exc)

            lt.submit(command, source).add_done_callback(done)
    finally:
        lt.shutdown()
        time.sleep(2 * SEND_EVERY_S)  # the last answers
        stop.set()
        hub.wake.set()
        sender.join(2)


class LoopProcess:
    """The loop in a child process, behind the surface the server uses of :class:`LoopThread`:
    ``submit``, ``start``, ``shutdown``, ``is_alive``, ``rig``; its blocks, state and results
    arrive in ``hub``."""

    def __init__(self, hub: Hub, settings: LiveSettings | None = None, recordings: Path = Path("recordings")):
        self.hub = hub
        self.rig = NOMINAL_RIG
        ctx = mp.get_context("spawn")
        cmd_r, self._cmd_w = ctx.Pipe(duplex=False)
        self._out_r, out_w = ctx.Pipe(duplex=False)
        self.process = ctx.Process(
            target=loop_main,
            args=(cmd_r, out_w, settings or LiveSettings(), Path(recordings), os.getpid()),
            name="stribeck-loop",
            daemon=False,  # it has a child of its own, the capture writer; PR_SET_PDEATHSIG ends it with us
        )
        self._child_ends = (cmd_r, out_w)
        self._lock = threading.Lock()  # guards _futures, _next, _closed and the command pipe
        self._futures: dict[int, cf.Future] = {}
        self._next = 0
        self._closed = False
        self._state: dict = {}
        self._not_shown = 0
        self._reader = threading.Thread(target=self._read, name="stribeck-loop-reader", daemon=True)

    def start(self) -> None:
        self.process.start()
        for end in self._child_ends:  # the child holds them now; EOF reaches us when it exits
            end.close()
        self._reader.start()

    def is_alive(self) -> bool:
        return self.process.is_alive() and self._reader.is_alive()

    def submit(self, command, source: str = "api") -> cf.Future:
        fut: cf.Future = cf.Future()
        with self._lock:
            if self._closed:
                fut.set_exception(CommandError("the loop is shutting down"))
                return fut
            self._next += 1
            self._futures[self._next] = fut
            try:
                self._cmd_w.send(("command", self._next, command, source))
            except (BrokenPipeError, OSError):
                self._futures.pop(self._next)
                fut.set_exception(CommandError("the loop process is not running"))
        return fut

    def shutdown(self, timeout_s: float = 5.0) -> None:
        with self._lock:
            self._closed = True
            with contextlib.suppress(BrokenPipeError, OSError):
                self._cmd_w.send(("stop",))
        self.process.join(timeout_s)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(2)
        self._reader.join(2)
        self._cmd_w.close()
        self._fail_pending("the loop is shutting down")

    # --- the reader thread -------------------------------------------------------------------
    def _read(self) -> None:
        while True:
            try:
                msg = self._out_r.recv()
            except (EOFError, OSError):
                break
            answered = False
            for item in msg:
                kind = item[0]
                if kind == "block":
                    _, tr, state, not_shown = item
                    if state is not None and "_same" in state:  # members unchanged since the last
                        same = state.pop("_same")
                        state = {**state, **{k: self._state[k] for k in same}}
                    if state is not None or not_shown != self._not_shown:
                        self._state = {**(state or self._state), "blocks_not_shown": not_shown}
                        self._not_shown = not_shown
                    self.hub.publish(tr, self._state)
                elif kind == "lateness":
                    self.hub.record_lateness(item[1], item[2])
                elif kind == "artifact":
                    self.hub.set_artifact(item[1], item[2])
                elif kind == "answer":
                    _, cid, ok, value = item
                    with self._lock:
                        fut = self._futures.pop(cid, None)
                    if fut is not None:
                        fut.set_result(value) if ok else fut.set_exception(value)
                    answered = True
            if answered:
                self.hub.notify_command()
        self._out_r.close()
        self.process.join(1)
        code = self.process.exitcode
        if not self._closed:
            log.error("the loop process exited (code %s)", code)
            self.hub.set_state({**self._state, "error": f"the loop process exited (code {code})"})
        self._fail_pending(f"the loop process exited (code {code})")

    def _fail_pending(self, reason: str) -> None:
        with self._lock:
            pending, self._futures = self._futures, {}
        for fut in pending.values():
            if not fut.done():
                fut.set_exception(CommandError(reason))
