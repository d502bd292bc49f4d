"""Hand-off from the loop thread to its consumers (websocket clients, the panel, captures).

The loop thread calls :meth:`Hub.publish` once per block with the block's trace and a state
snapshot (a plain dict it never touches again). Consumers read blocks by sequence number;
the ring is bounded, so a consumer that falls behind loses the oldest blocks and learns how
many. The loop never waits for a consumer. ``listeners`` are called on the loop thread when a
command was applied, so consumers can send an early frame; they must be quick and
thread-safe (e.g. ``asyncio_loop.call_soon_threadsafe``).
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable

from core.trace import Trace


class Hub:
    def __init__(self, max_blocks: int = 4096) -> None:
        self._lock = threading.Lock()  # guards _blocks, _seq, _state
        self._blocks: deque[tuple[int, Trace]] = deque(maxlen=max_blocks)
        self._seq = 0
        self._state: dict = {}
        self._listeners: list[Callable[[], None]] = []
        self._artifacts: dict = {}

    def publish(self, trace: Trace, state: dict) -> int:
        with self._lock:
            self._seq += 1
            self._blocks.append((self._seq, trace))
            self._state = state
            return self._seq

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

    def state(self) -> dict:
        """The latest state snapshot (do not mutate)."""
        with self._lock:
            return self._state

    def since(self, seq: int) -> tuple[list[tuple[int, Trace]], int]:
        """Blocks after ``seq`` as (seq, trace) pairs, and how many were lost because the ring
        moved on before they were read."""
        with self._lock:
            if not self._blocks:
                return [], 0
            first = self._blocks[0][0]
            lost = max(0, first - seq - 1)
            start = max(seq + 1, first) - first
            return list(self._blocks)[start:], lost

    def set_artifact(self, name: str, value) -> None:
        """Publish a finished result (identification, training): immutable data, replaced whole."""
        with self._lock:
            self._artifacts = {**self._artifacts, name: value}

    def artifact(self, name: str):
        with self._lock:
            return self._artifacts.get(name)
