"""The loop in a process of its own, as dSPACE ran it on its board and COCKPIT on the host.

In one process the loop thread shares the interpreter lock with uvicorn, viser and the panel's
sync thread, and that lock alone made the loop late by milliseconds with browsers watching
(docs/performance.md). Here a child process (spawned) runs the same :class:`LoopThread`, and
the server sees it through the same two doors as before:

- :meth:`LoopProcess.submit` puts a validated command on a pipe to the child and returns a
  future, resolved when the child's answer comes back;
- a reader thread turns what the child sends into :class:`~stribeck.server.hub.Hub` calls in this
  process (blocks with the latest state, finished results, command answers), so consumers
  read the hub exactly as they did.

What crosses the pipes is the loop section of :mod:`stribeck.server.messages`. The child never
waits for this process: its loop thread puts each block on a local queue and goes on; a sender
thread batches the queue into one pipe message at most every SEND_EVERY_S. If this process
stops reading, the child drops blocks for display (counted in the state as
``blocks_not_shown``), never commands' answers, and the loop keeps its time. Captures are
written from the child (its writer process is the child's child), so they hold every sample.
"""

from __future__ import annotations

import concurrent.futures as cf
import functools
import logging
import multiprocessing as mp
import os
import queue
import signal
import sys
import threading
import time
from collections import deque
from pathlib import Path

from stribeck.core.params import NOMINAL_RIG
from stribeck.core.proc import die_with_parent, one_math_thread
from stribeck.core.trace import Trace
from stribeck.server.commands import MAX_PENDING_COMMANDS, CommandError, LoopBusyError, StopOp
from stribeck.server.hub import Hub
from stribeck.server.live import LiveSettings
from stribeck.server.loop.thread import LoopThread
from stribeck.server.messages import (
    LoopAnswer,
    LoopArtifact,
    LoopBlock,
    LoopCommand,
    LoopLateness,
    LoopOut,
    LoopPublished,
    LoopStop,
    StateUpdate,
)
from stribeck.server.realtime import (
    RT_PRIORITY_HELPERS,
    freeze_after_full_collections,
    name_thread,
    set_realtime,
)
from stribeck.server.state import LoopState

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
100 000. At max speed the sender waits after each message for its share, since unpickling more
cost the server's CPU more than the display gains (docs/performance.md)"""
SLOW_STATE = ("captures", "cycle_rms_history_rps")
"""state members the loop's snapshot keeps as the same object while they do not change: sent
once, then named in :attr:`StateUpdate.same` (they are most of a state's pickled size, and the
state goes 100 times a second)"""


class _ChildHub:
    """What the loop thread sees as its hub, in the child: each call becomes an item on a
    local queue (never blocks); the sender thread ships them in order."""

    def __init__(self) -> None:
        self.items: deque[LoopPublished | LoopArtifact | LoopAnswer] = deque()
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
        self.items.append(LoopPublished(trace, state))
        self.wake.set()
        return 0

    def notify_command(self) -> None:  # the parent notifies its own listeners on each answer
        pass

    def record_lateness(self, late_s, steal_s) -> None:
        self.lateness.extend(zip(late_s, steal_s, strict=True))

    def set_artifact(self, name: str, value) -> None:
        self.items.append(LoopArtifact(name, value))
        self.wake.set()

    def answer(self, cid: int, ok: bool, value) -> None:
        self.items.append(LoopAnswer(cid, ok, value))
        self.wake.set()
        self.answered.set()


def _slim(state: LoopState, sent: dict) -> StateUpdate:
    """``state`` without the SLOW_STATE members that are the very objects sent last time (None in
    their place, their names in ``same``: the parent takes them from the state it holds); ``sent``
    keeps the members as sent."""
    same = tuple(k for k in SLOW_STATE if k in sent and getattr(state, k) is sent[k])
    sent.update({k: getattr(state, k) for k in SLOW_STATE})
    if not same:
        return StateUpdate(state)
    return StateUpdate(state.replace(**dict.fromkeys(same)), same)


class _Batcher:
    """The sender's side of the child hub's queue: each call of :meth:`take` drains it into one
    pipe message, consecutive blocks merged into one."""

    def __init__(self, hub: _ChildHub) -> None:
        self.hub = hub
        self._last_state: dict | None = None  # the state of the last block sent
        self._sent: dict = {}  # the SLOW_STATE members last sent

    def take(self) -> list[LoopOut]:
        msg: list[LoopOut] = []
        blocks: list[LoopPublished] = []
        while self.hub.items:
            match item := self.hub.items.popleft():
                case LoopPublished():
                    blocks.append(item)
                case _:
                    if blocks:  # keep order: a command's answer comes after the block that applied it
                        msg.append(self._merged(blocks))
                        blocks = []
                    msg.append(item)
        if blocks:
            msg.append(self._merged(blocks))
        late = [self.hub.lateness.popleft() for _ in range(len(self.hub.lateness))]
        if late:
            msg.append(LoopLateness(tuple(a for a, _ in late), tuple(b for _, b in late)))
        return msg

    def _merged(self, blocks: list[LoopPublished]) -> LoopBlock:
        """One trace of the newest MAX_SAMPLES_PER_SEND samples of ``blocks`` (all of them at
        x1 and x10; at max speed, where a block holds 10 000 samples of simulated time that
        passes in a millisecond, the display gets the newest part of each batch)."""
        n, keep = 0, []
        for b in reversed(blocks):
            keep.append(b.trace)
            n += len(b.trace)
            if n >= MAX_SAMPLES_PER_SEND:
                break
        tr = keep[0] if len(keep) == 1 else Trace.concat(keep[::-1])
        if len(tr) > MAX_SAMPLES_PER_SEND:
            tr = Trace({k: v[-MAX_SAMPLES_PER_SEND:] for k, v in tr.signals.items()}, tr.meta)
        self.hub.blocks_dropped += len(blocks) - len(keep)
        state = blocks[-1].state
        update = _slim(state, self._sent) if state is not self._last_state else None
        self._last_state = state
        return LoopBlock(tr, update, self.hub.blocks_dropped)


def _send_loop(hub: _ChildHub, out, stop: threading.Event) -> None:
    """The child's sender: drain the queue, merge consecutive blocks into one trace, send."""
    name_thread("stribeck-send")
    batcher = _Batcher(hub)
    while not stop.is_set():
        hub.wake.wait(0.1)
        hub.wake.clear()
        hub.answered.clear()
        msg = batcher.take()
        if msg:
            try:
                out.send(msg)
            except (BrokenPipeError, EOFError, OSError):  # the server is gone
                return
        samples = sum(len(item.trace) for item in msg if isinstance(item, LoopBlock))
        hub.answered.wait(max(SEND_EVERY_S, samples / MAX_SAMPLES_PER_S))


def _answer(hub: _ChildHub, cid: int, fut: cf.Future) -> None:
    exc = fut.exception()
    hub.answer(cid, exc is None, fut.result() if exc is None else exc)


def _serve_commands(commands, lt: LoopThread, hub: _ChildHub) -> None:
    """Submit each command from the pipe to the loop thread until a stop or the pipe's end."""
    while True:
        try:
            item = commands.recv()
        except (EOFError, OSError):  # the server closed the pipe or died
            return
        match item:
            case LoopStop():
                return
            case LoopCommand(cid=cid, command=command, source=source):
                lt.submit(command, source).add_done_callback(functools.partial(_answer, hub, cid))


def loop_main(commands, out, settings: LiveSettings, recordings: Path, parent_pid: int) -> None:
    """The child process: a LoopThread, a command reader (this thread) and a sender thread."""
    die_with_parent()
    name_thread("stribeck-cmds")
    for sig in (signal.SIGINT, signal.SIGTERM):  # Ctrl-C or a stop of the group: the server stops us,
        signal.signal(sig, signal.SIG_IGN)  # after its last answers (and we die with it regardless)
    sys.setswitchinterval(0.0005)
    one_math_thread()
    hub = _ChildHub()
    freeze_after_full_collections()
    lt = LoopThread(hub, settings, recordings=recordings)
    lt.capture.writer.ensure_started()  # before the class below: the writer runs as a normal process
    helpers = set_realtime(RT_PRIORITY_HELPERS)  # this thread and the sender; the loop raises itself when paced
    lt.loop_process = {"pid": os.getpid(), "helpers": helpers}
    stop = threading.Event()
    sender = threading.Thread(target=_send_loop, args=(hub, out, stop), name="stribeck-loop-sender", daemon=True)
    sender.start()
    lt.start()
    try:
        _serve_commands(commands, lt, hub)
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
        self._lock = threading.Lock()  # guards _futures, _next and _closed
        self._futures: dict[int, cf.Future] = {}
        self._next = 0
        self._closed = False
        self._state: LoopState | None = None  # the latest state, whole: the reader thread's alone
        self._not_shown = 0
        self._reader = threading.Thread(target=self._read, name="stribeck-loop-reader", daemon=True)
        # the pipe's writer: a loop process that stops reading fills the pipe, and then this
        # thread waits, not the server's event loop; submit() refuses past MAX_PENDING_COMMANDS
        self._outbox: queue.SimpleQueue[LoopCommand | LoopStop] = queue.SimpleQueue()
        self._sender = threading.Thread(target=self._send, name="stribeck-loop-commands", daemon=True)

    def start(self) -> None:
        self.process.start()
        for end in self._child_ends:  # the child holds them now; EOF reaches us when it exits
            end.close()
        self._reader.start()
        self._sender.start()

    def is_alive(self) -> bool:
        return self.process.is_alive() and self._reader.is_alive()

    def submit(self, command, source: str = "api") -> cf.Future:
        fut: cf.Future = cf.Future()
        with self._lock:
            if self._closed:
                fut.set_exception(CommandError("the loop is shutting down"))
                return fut
            if len(self._futures) >= MAX_PENDING_COMMANDS and not isinstance(command, StopOp):
                fut.set_exception(LoopBusyError())
                return fut
            self._next += 1
            self._futures[self._next] = fut
            self._outbox.put(LoopCommand(self._next, command, source))
        return fut

    def _send(self) -> None:
        """The commands to the pipe, in order, until the stop; a broken pipe fails the rest."""
        while True:
            item = self._outbox.get()
            try:
                self._cmd_w.send(item)
            except (BrokenPipeError, OSError):
                self._fail_pending("the loop process is not running")
                if isinstance(item, LoopStop):
                    return
                continue
            if isinstance(item, LoopStop):
                return

    def shutdown(self, timeout_s: float = 5.0) -> None:
        with self._lock:
            self._closed = True
            self._outbox.put(LoopStop())
        self.process.join(timeout_s)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(2)
        self._sender.join(2)
        self._reader.join(2)
        if not self._sender.is_alive():  # else it is still in send(), and the pipe goes with the process
            self._cmd_w.close()
        self._fail_pending("the loop is shutting down")

    # --- the reader thread -------------------------------------------------------------------
    def _read(self) -> None:
        while True:
            try:
                msg = self._out_r.recv()
            except (EOFError, OSError):
                break
            if self._take(msg):
                self.hub.notify_command()
        self._out_r.close()
        self.process.join(1)
        code = self.process.exitcode
        if not self._closed:
            log.error("the loop process exited (code %s)", code)
            if self._state is not None:
                self.hub.set_state(self._state.replace(error=f"the loop process exited (code {code})"))
        self._fail_pending(f"the loop process exited (code {code})")

    def _take(self, msg: list[LoopOut]) -> bool:
        """Hand each item of one message to the hub, in order; True where one answered a command."""
        answered = False
        for item in msg:
            match item:
                case LoopBlock():
                    self._publish(item)
                case LoopLateness(late_s=late_s, steal_s=steal_s):
                    self.hub.record_lateness(late_s, steal_s)
                case LoopArtifact(name=name, value=value):
                    self.hub.set_artifact(name, value)
                case LoopAnswer():
                    self._resolve(item)
                    answered = True
        return answered

    def _publish(self, block: LoopBlock) -> None:
        update, not_shown = block.state, block.blocks_not_shown
        if update is not None:  # the members named in `same` are unchanged since the last update
            same = {k: getattr(self._state, k) for k in update.same}
            self._state = update.values.replace(**same, blocks_not_shown=not_shown)
            self._not_shown = not_shown
        elif not_shown != self._not_shown and self._state is not None:
            self._state = self._state.replace(blocks_not_shown=not_shown)
            self._not_shown = not_shown
        self.hub.publish(block.trace, self._state)

    def _resolve(self, answer: LoopAnswer) -> None:
        with self._lock:
            fut = self._futures.pop(answer.cid, None)
        if fut is not None:
            if answer.ok:
                fut.set_result(answer.value)
            else:
                fut.set_exception(answer.value)

    def _fail_pending(self, reason: str) -> None:
        with self._lock:
            pending, self._futures = self._futures, {}
        for fut in pending.values():
            if not fut.done():
                fut.set_exception(CommandError(reason))
