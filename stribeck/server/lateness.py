"""The lateness of every block the loop paced, with the CPU time the hypervisor took from the
machine during each, kept in a ring and summed up only when asked (``GET /api/loop/lateness``),
off the loop's time. A block near a steal is counted apart: a virtual machine's CPU that the
host does not run stops the loop too, and no setting of the loop's own can help that."""

from __future__ import annotations

import threading
from collections.abc import Iterable

import numpy as np

LATENESS_RING = 1 << 16
"""blocks whose lateness the ring keeps (5.5 min at x1)"""
STEAL_BEFORE_BLOCKS = 2
"""blocks before one that saw steal that count as hit by it: /proc/stat counts steal in 10 ms
ticks, at the next tick of the CPU it hit"""
STEAL_AFTER_BLOCKS = 10
"""blocks after one that saw steal that count as hit by it (then more while the loop is still
catching up: see :func:`near_steal`)"""


def near_steal(stolen: np.ndarray, late_ms: np.ndarray) -> np.ndarray:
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


def summary(late_ms: np.ndarray, steal_s: np.ndarray) -> dict:
    """Percentiles of ``late_ms`` [ms] and what a steal (``steal_s`` during each block [s]) may
    explain of them: the body of ``GET /api/loop/lateness``."""
    if late_ms.size == 0:
        return {"blocks": 0}
    p50, p99, p999 = np.percentile(late_ms, (50, 99, 99.9))
    near = near_steal(steal_s > 0, late_ms)
    clear = late_ms[~near]
    return {
        "blocks": int(late_ms.size),
        "p50_ms": float(p50),
        "p99_ms": float(p99),
        "p99_9_ms": float(p999),
        "max_ms": float(late_ms.max()),
        "over_2_ms": int((late_ms > 2.0).sum()),
        "over_10_ms": int((late_ms > 10.0).sum()),
        "steal_ms": float(steal_s.sum() * 1e3),
        "blocks_near_steal": int(near.sum()),
        "max_ms_without_steal": float(clear.max()) if clear.size else None,
        "over_10_ms_without_steal": int((clear > 10.0).sum()),
    }


class LatenessRing:
    """The lateness and the steal of the last ``size`` blocks [s]; thread-safe."""

    def __init__(self, size: int = LATENESS_RING) -> None:
        self._lock = threading.Lock()  # guards _late_s, _steal_s, _n
        self._size = size
        # written through now (np.full), where np.zeros' pages would come one by one as the ring
        # fills, and show as the server's RSS growing for minutes
        self._late_s = np.full(size, 0.0)
        self._steal_s = np.full(size, 0.0)
        self._n = 0  # blocks recorded so far

    def record(self, late_s: Iterable[float], steal_s: Iterable[float] | None = None) -> None:
        """The lateness of the blocks just paced [s], and the CPU time the hypervisor took from
        the machine during each [s] (0 where not given)."""
        v = np.fromiter(late_s, float)
        st = np.zeros(v.size) if steal_s is None else np.fromiter(steal_s, float, count=v.size)
        with self._lock:
            i = np.arange(self._n, self._n + v.size) % self._size
            self._late_s[i] = v
            self._steal_s[i] = st
            self._n += v.size

    def summary(self, blocks: int) -> dict:
        """:func:`summary` of the last ``blocks`` blocks (every one of them, up to the ring's size)."""
        with self._lock:
            n = min(blocks, self._n, self._size)
            i = np.arange(self._n - n, self._n) % self._size
            late_ms = self._late_s[i] * 1e3
            steal_s = self._steal_s[i]
        return summary(late_ms, steal_s)
