"""Hand-off from the loop to its consumers (websocket clients, the panel, captures).

The loop calls :meth:`Hub.publish` once per block with the block's trace and a state snapshot
(a plain dict it never touches again). Consumers read blocks by sequence number; the ring is
bounded, so a consumer that falls behind loses the oldest blocks and learns how many. The loop
never waits for a consumer. ``listeners`` are called when a command was applied, on the thread
that hands the hub the loop's answers (the loop thread, or the loop process's reader), so
consumers can send an early frame; they must be quick and thread-safe (e.g.
``asyncio_loop.call_soon_threadsafe``). Each block's lateness goes to a
:class:`~stribeck.server.lateness.LatenessRing`.
"""

from __future__ import annotations

import itertools
import threading
from collections import deque
from collections.abc import Callable, Iterable

from stribeck.core.trace import Trace
from stribeck.server.lateness import LATENESS_RING, LatenessRing
from stribeck.server.state import LoopState

RING_BLOCKS = 1024
"""blocks the hub keeps for its readers (5.1 s of the loop's wall time, at any speed): the panel
reads up to 1024 since its last update (``stribeck.web.panel.PLOT_BLOCKS``), a websocket frame the
newest 256. No more: each block is about 14 kB of Python objects (its trace's arrays), churned
through the C heap at 200 blocks a second."""


class Hub:
    """The newest blocks, the latest state, the finished results and the lateness record."""

    def __init__(self, max_blocks: int = RING_BLOCKS, lateness_blocks: int = LATENESS_RING) -> None:
        self._lock = threading.Lock()  # guards _blocks, _seq, _state, _listeners, _artifacts
        self._blocks: deque[tuple[int, Trace]] = deque(maxlen=max_blocks)
        self._seq = 0
        self._state: LoopState | None = None  # None until the loop's first block
        self._listeners: list[Callable[[], None]] = []
        self._artifacts: dict = {}
        self._lateness = LatenessRing(lateness_blocks)

    def publish(self, trace: Trace, state: LoopState) -> int:
        with self._lock:
            self._seq += 1
            self._blocks.append((self._seq, trace))
            self._state = state
            return self._seq

    def set_state(self, state: LoopState) -> None:
        """Replace the state without a block (the loop's process has exited: say so)."""
        with self._lock:
            self._state = state

    def notify_command(self) -> None:
        for fn in list(self._listeners):
            try:
                fn()
            except Exception:  # a broken listener must not hurt the loop
                self.remove_listener(fn)

    def add_listener(self, fn: Callable[[], None]) -> None:
        with self._lock:
            self._listeners.append(fn)

    def remove_listener(self, fn: Callable[[], None]) -> None:
        with self._lock:
            if fn in self._listeners:
                self._listeners.remove(fn)

    @property
    def seq(self) -> int:
        with self._lock:
            return self._seq

    def state(self) -> LoopState | None:
        """The latest state snapshot (None before the loop's first block)."""
        with self._lock:
            return self._state

    def since(self, seq: int, newest: int | None = None) -> tuple[list[tuple[int, Trace]], int]:
        """Blocks after ``seq`` as (seq, trace) pairs, at most the ``newest`` of them, and how
        many were lost: the ring moved on before they were read, or they were older than the
        ``newest`` (a reader that fell behind catches up at once, its work bounded)."""
        with self._lock:
            if not self._blocks:
                return [], 0
            first = self._blocks[0][0]
            lost = max(0, first - seq - 1)
            n = len(self._blocks) - (max(seq + 1, first) - first)
            take = n if newest is None else max(0, min(n, newest))
            out = list(itertools.islice(reversed(self._blocks), take))
        out.reverse()
        return out, lost + n - take

    def record_lateness(self, late_s: Iterable[float], steal_s: Iterable[float] | None = None) -> None:
        """The lateness of the blocks just paced [s] (the loop's own view, or its child's), and the
        CPU time the hypervisor took from the machine during each [s] (0 where not given)."""
        self._lateness.record(late_s, steal_s)

    def lateness(self, blocks: int) -> dict:
        """Percentiles of the lateness of the last ``blocks`` blocks [ms] and what steal explains
        of them (:func:`stribeck.server.lateness.summary`), computed when asked, not on the loop's
        time."""
        return self._lateness.summary(blocks)

    def set_artifact(self, name: str, value) -> None:
        """Publish a finished result (identification, training): immutable data, replaced whole."""
        with self._lock:
            self._artifacts = {**self._artifacts, name: value}

    def artifact(self, name: str):
        with self._lock:
            return self._artifacts.get(name)
