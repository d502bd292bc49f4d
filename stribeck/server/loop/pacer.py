"""The loop's pacing: each block waits for its deadline on the wall clock (x1, x10) or none
(as fast as possible); the lateness window and its percentiles, the real-time factor, and the
events of a late block or a stall.

Runs on the loop thread only: :meth:`Pacer.open` there, since its clocks read that thread's own
counters (schedstat, getrusage)."""

from __future__ import annotations

import logging
import resource
import threading
import time
from collections import deque
from collections.abc import Callable

import numpy as np

from stribeck.server.realtime import RT_PRIORITY, SchedClock, StealClock, set_realtime

log = logging.getLogger("stribeck.loop")

BLOCK_S = 0.005
"""wall-clock length of one block when paced [s]: 200 blocks per second at x1 and x10"""
BLOCK_MAX_SPEED_S = 1.0
"""block length when running as fast as possible [s]: 10 000 steps, under a millisecond of wall
time here. Commands (a stop, a home) take effect between blocks: blocks of 5 s ran the carriage
into its end stop at 3 rps before a home could act, for little more speed (docs/performance.md,
"Speed max, profiled")"""
LATENESS_WINDOW = 2000
"""blocks over which lateness percentiles are taken"""
STALL_S = 0.25
"""a block this late [s] is a stall: an event, and the loop goes on from now without catching up"""
LATE_BLOCK_S = 0.01
"""a block later by more than this [s] than the one before it (and not a stall; the blocks that
then catch up are no events) is an event ``late_block`` that says where its time went:
computing (``cpu_ms``), runnable but waiting for a CPU (``cpu_wait_ms``, the thread's
schedstat), or neither (``other_ms``: the interpreter lock, a page fault, I/O); with the
thread's counts over the block (getrusage): ``sleeps`` (voluntary context switches: 1 is the
pacing wait alone, more is a wait on a lock), ``preempted``, ``page_faults``, ``disk_faults``;
and ``steal_ms``, the time the hypervisor took from the machine's CPUs meanwhile (in a virtual
machine most late blocks come with it: docs/performance.md)"""
LATENESS_EVERY_S = 0.2
"""the lateness percentiles in the state are this fresh [s]"""
RATE_BLOCKS = 400
"""blocks over which the real-time factor is measured"""


def block_steps(speed_factor: float | None, dt_s: float) -> int:
    """Steps per block: BLOCK_S of wall time when paced (x10 steps ten times as many per block
    as x1, not ten times as many blocks: a block's own cost would cap x10 near x5 on a 2-core
    machine), BLOCK_MAX_SPEED_S when as fast as possible (``speed_factor`` None); ``dt_s``: the
    rig's step [s]."""
    block_s = BLOCK_MAX_SPEED_S if speed_factor is None else BLOCK_S * speed_factor
    return round(block_s / dt_s)


class Pacer:
    """Paces the loop's blocks and measures how late they are.

    ``stop``: set at shutdown (ends a wait); ``warm``: set once every kernel is compiled (the
    window leaves the warm-up out); ``record_lateness(late_s, steal_s)``: each block's figures
    (the hub's ring); ``event(kind, **detail)``: the loop's event log; ``realtime``: ask for
    the real-time scheduling class while paced."""

    def __init__(
        self,
        dt_s: float,
        stop: threading.Event,
        warm: threading.Event,
        record_lateness: Callable[[tuple, tuple], None],
        event: Callable[..., None],
        realtime: bool = True,
    ):
        self.dt_s = dt_s
        self.realtime = realtime
        self.scheduling = "normal"
        """the loop thread's scheduling class, as the kernel granted it"""
        self.lateness: deque[float] = deque(maxlen=LATENESS_WINDOW)
        """the latest blocks' lateness [s]"""
        self._stop, self._warm = stop, warm
        self._record, self._event = record_lateness, event
        self._paced: bool | None = None
        self._anchor: tuple[float, float] | None = None  # (wall [s], sim [s]) the deadlines count from
        self._prev_late = 0.0  # the last block's lateness [s]
        self._rate: deque[tuple[float, float]] = deque(maxlen=RATE_BLOCKS)  # (wall [s], sim [s])
        self._restart = False  # the server serves now: the window starts afresh
        self._stats: dict = {}
        self._stats_at = 0.0
        self._block0: tuple | None = None
        self._sched: SchedClock | None = None
        self._steal: StealClock | None = None

    # --- the loop thread's calls, in a block's order -------------------------------------------
    def open(self) -> None:
        self._sched = SchedClock()
        self._steal = StealClock()

    def close(self) -> None:
        self._sched.close()
        self._steal.close()

    def block_started(self) -> None:
        """The clocks a late block's event reads; none at max speed, where no block is late."""
        self._block0 = None if self._paced is False else self._clocks()

    def pace(self, start: float, sim_s: float, speed: float | None, blocks: int) -> None:
        """Wait for the deadline of the block that began at ``start`` (perf_counter [s]) and
        ended at simulated ``sim_s`` [s], at pacing factor ``speed`` (None: flat out);
        ``blocks``: how many blocks the loop has run, this one included."""
        if (speed is not None) != self._paced:  # real time when paced; never while it runs flat out
            self._paced = speed is not None
            self.scheduling = set_realtime(RT_PRIORITY if self._paced and self.realtime else None)
            self._steal.delta_s()  # paced blocks count the steal from here
        now = time.perf_counter()
        self._rate.append((now, sim_s))
        if speed is None:  # flat out: no block is late, and the clocks' reads (/proc) are skipped
            self._anchor = None
            self.keep_lateness(0.0)
            self._record((0.0,), (0.0,))
            time.sleep(0)  # let the API threads have the interpreter
            return
        if self._anchor is None:
            self._anchor = (start, sim_s - block_steps(speed, self.dt_s) * self.dt_s)
        wall0, sim0 = self._anchor
        deadline = wall0 + (sim_s - sim0) / speed
        if deadline > now:
            self._stop.wait(deadline - now)
        late = time.perf_counter() - deadline
        stolen = self._steal.delta_s()  # since the last wake: this block and its wait
        # an event for the block that made the loop late, not for each that catches up after it
        if late - self._prev_late > LATE_BLOCK_S and late <= STALL_S and blocks > 1:
            self._late_block(start, now, deadline, late, stolen)
        self._prev_late = max(0.0, late)
        self.keep_lateness(max(0.0, late))
        self._record((max(0.0, late),), (stolen,))
        if late > STALL_S:  # fell far behind (stopped, swapped out): a new time base, no sprint
            self._anchor = None
            if blocks > 1:  # the first block loads the compiled loop: slow, not a stall
                self._event("stall", length_s=round(late, 3))
                log.warning("the loop stalled for %.3f s; it goes on at real time from now", late)

    # --- what commands change ------------------------------------------------------------------
    def new_speed(self) -> None:
        """The speed changed: deadlines from the next block on, and the real-time factor of the
        new speed, not a mix of both."""
        self._anchor = None
        self._rate.clear()

    def new_mode(self) -> None:
        """The real-time factor of the new mode, not a mix with the last (identify's ramp steps
        10 samples a block, idle 10 000)."""
        self._rate.clear()

    def serving(self) -> None:
        """The server serves now: the lateness window starts afresh at the next block."""
        self._restart = True

    # --- figures -------------------------------------------------------------------------------
    def keep_lateness(self, late_s: float) -> None:
        """One block's lateness [s] into the window of the state's percentiles, once start-up is
        over: not while the warm-up compiles (it holds the interpreter lock in turns with the
        loop), and the window starts afresh when the server serves (its own start shares the
        CPUs)."""
        if not self._warm.is_set():
            return
        if self._restart:
            self.lateness.clear()
            self._stats = {}
            self._restart = False
        self.lateness.append(late_s)

    def lateness_stats(self) -> dict:
        """Percentiles of the lateness window [ms], recomputed at most every LATENESS_EVERY_S:
        sorting 2000 values for each 4 ms snapshot was a measurable share of the loop."""
        now = time.perf_counter()
        if now - self._stats_at >= LATENESS_EVERY_S or not self._stats:
            lat = np.array(self.lateness) * 1e3 if self.lateness else np.zeros(1)
            p50, p99 = np.percentile(lat, (50, 99))
            self._stats = {
                "lateness_p50_ms": float(p50),
                "lateness_p99_ms": float(p99),
                "lateness_max_ms": float(lat.max()),
                "lateness_window_blocks": len(self.lateness),
            }
            self._stats_at = now
        return self._stats

    def rate(self) -> tuple[float, float]:
        """(real-time factor, simulated steps per wall second) over the latest blocks; zeros
        until two are in."""
        rtf, sps = 0.0, 0.0
        if len(self._rate) > 1:
            (w0, s0), (w1, s1) = self._rate[0], self._rate[-1]
            if w1 > w0:
                rtf = (s1 - s0) / (w1 - w0)
                sps = rtf / self.dt_s
        return rtf, sps

    # --- late blocks ---------------------------------------------------------------------------
    def _clocks(self) -> tuple:
        return time.thread_time(), self._sched.read_s(), resource.getrusage(resource.RUSAGE_THREAD)

    def _late_block(self, start: float, now: float, deadline: float, late: float, stolen: float) -> None:
        if self._block0 is None:  # the first paced block after max speed
            return
        cpu0, wait0, ru0 = self._block0
        wall = time.perf_counter() - start
        cpu = time.thread_time() - cpu0
        wait = self._sched.read_s() - wait0
        ru = resource.getrusage(resource.RUSAGE_THREAD)
        slept = max(0.0, deadline - now)
        self._event(
            "late_block",
            late_ms=round(late * 1e3, 2),
            block_ms=round(wall * 1e3, 2),
            cpu_ms=round(cpu * 1e3, 2),
            cpu_wait_ms=round(wait * 1e3, 2),
            other_ms=round(max(0.0, wall - slept - cpu - wait) * 1e3, 2),
            sleeps=ru.ru_nvcsw - ru0.ru_nvcsw,
            preempted=ru.ru_nivcsw - ru0.ru_nivcsw,
            page_faults=ru.ru_minflt - ru0.ru_minflt,
            disk_faults=ru.ru_majflt - ru0.ru_majflt,
            steal_ms=round(stolen * 1e3, 1),
        )
