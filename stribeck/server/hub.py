"""Hand-off from the loop thread to its consumers (websocket clients, the panel, captures).

The loop thread calls :meth:`Hub.publish` once per block with the block's trace and a state
snapshot (a plain dict it never touches again). Consumers read blocks by sequence number;
the ring is bounded, so a consumer that falls behind loses the oldest blocks and learns how
many. The loop never waits for a consumer. ``listeners`` are called on the loop thread when a
command was applied, so consumers can send an early frame; they must be quick and
thread-safe (e.g. ``asyncio_loop.call_soon_threadsafe``).
"""

from __future__ import annotations

import itertools
import threading
from collections import deque
from collections.abc import Callable, Iterable

import numpy as np

from stribeck.core.trace import Trace

LATENESS_RING = 1 << 16
"""blocks whose lateness the hub keeps for :meth:`Hub.lateness` (5.5 min at x1)"""
STEAL_BEFORE_BLOCKS = 2
"""blocks before one that saw steal that count as hit by it: /proc/stat counts steal in 10 ms
ticks, at the next tick of the CPU it hit"""
STEAL_AFTER_BLOCKS = 10
"""blocks after one that saw steal that count as hit by it (then more while the loop is still
catching up: see :func:`_near`)"""


def _near(stolen: np.ndarray, late_ms: np.ndarray) -> np.ndarray:
    """Which blocks a steal may have made late: those from STEAL_AFTER_BLOCKS after a block
    that saw steal to STEAL_BEFORE_BLOCKS before it, and after those every block of the same
    catch-up: after 100 ms taken the loop catches up over the next 20 blocks or so (about
    4.7 ms a block at x1), each late by what is left, so a block whose lateness is below its
    predecessor's belongs to the late block that started the run."""
    c = np.concatenate(([0], np.cumsum(stolen)))
    k = np.arange(stolen.size)
    hi = np.minimum(k + STEAL_BEFORE_BLOCKS + 1, stolen.size)
    lo = np.maximum(k - STEAL_AFTER_BLOCKS, 0)
    near = c[hi] - c[lo] > 0
    # runs of a catch-up: each block later than 0 and less late than the one before it
    catching_up = np.concatenate(([False], (late_ms[1:] < late_ms[:-1]) & (late_ms[1:] > 0)))
    run = np.cumsum(~catching_up)  # the run's id: its first block is not catching up
    hits = np.concatenate(([0], np.cumsum(near)))
    first = np.flatnonzero(~catching_up)  # where each run starts
    return hits[k + 1] - hits[first[run - 1]] > 0


RING_BLOCKS = 1024
"""blocks the hub keeps for its readers (5.1 s of the loop's wall time, at any speed): the panel
reads up to 1024 since its last update (``stribeck.web.panel.PLOT_BLOCKS``), a websocket frame the newest
256. Each block is about 14 kB of Python objects (its trace's arrays): 4096 blocks held 58 MB,
churned through the C heap at 200 blocks a second (the soak's tracemalloc)."""


class Hub:
    def __init__(self, max_blocks: int = RING_BLOCKS) -> None:
        self._lock = threading.Lock()  # guards _blocks, _seq, _state
        self._blocks: deque[tuple[int, Trace]] = deque(maxlen=max_blocks)
        self._seq = 0
        self._state: dict = {}
        self._listeners: list[Callable[[], None]] = []
        self._artifacts: dict = {}
        # written through now (np.full), where np.zeros' pages would come one by one as the ring
        # fills: 1 MB of RSS growth over the first 5.5 minutes of a soak
        self._lat = np.full(LATENESS_RING, 0.0)  # lateness of each block [s], a ring
        self._steal = np.full(LATENESS_RING, 0.0)  # CPU time the hypervisor took during each block [s]
        self._lat_n = 0  # blocks recorded so far

    def publish(self, trace: Trace, state: dict) -> int:
        with self._lock:
            self._seq += 1
            self._blocks.append((self._seq, trace))
            self._state = state
            return self._seq

    def set_state(self, state: dict) -> None:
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

    def state(self) -> dict:
        """The latest state snapshot (do not mutate)."""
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
        v = np.fromiter(late_s, float)
        st = np.zeros(v.size) if steal_s is None else np.fromiter(steal_s, float, count=v.size)
        with self._lock:
            i = np.arange(self._lat_n, self._lat_n + v.size) % LATENESS_RING
            self._lat[i] = v
            self._steal[i] = st
            self._lat_n += v.size

    def lateness(self, blocks: int) -> dict:
        """Percentiles of the lateness of the last ``blocks`` blocks [ms] (every one of them, up
        to LATENESS_RING), computed here, when asked, not on the loop's time."""
        with self._lock:
            n = min(blocks, self._lat_n, LATENESS_RING)
            i = np.arange(self._lat_n - n, self._lat_n) % LATENESS_RING
            v = self._lat[i] * 1e3
            steal = self._steal[i]
        stolen = steal > 0
        if n == 0:
            return {"blocks": 0}
        p50, p99, p999 = np.percentile(v, (50, 99, 99.9))
        near = _near(stolen, v)
        clear = v[~near]
        return {
            "blocks": int(n),
            "p50_ms": float(p50),
            "p99_ms": float(p99),
            "p99_9_ms": float(p999),
            "max_ms": float(v.max()),
            "over_2_ms": int((v > 2.0).sum()),
            "over_10_ms": int((v > 10.0).sum()),
            "steal_ms": float(steal.sum() * 1e3),
            "blocks_near_steal": int(near.sum()),
            "max_ms_without_steal": float(clear.max()) if clear.size else None,
            "over_10_ms_without_steal": int((clear > 10.0).sum()),
        }

    def set_artifact(self, name: str, value) -> None:
        """Publish a finished result (identification, training): immutable data, replaced whole."""
        with self._lock:
            self._artifacts = {**self._artifacts, name: value}

    def artifact(self, name: str):
        with self._lock:
            return self._artifacts.get(name)
