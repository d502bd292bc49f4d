"""What the loop and the server need at run time to keep the loop's time: the real-time
scheduling class, OS thread names, the C heap's settings, the cyclic
collector's freeze, and the two procfs clocks the loop reads on every block (its own wait for a
CPU, the hypervisor's steal) to tell its lateness from CPU time taken away from it. Linux; elsewhere each call does
nothing and says so. The benchmarks' /proc measurements live in :mod:`stribeck.bench.procstat`;
the figures behind each setting are in docs/performance.md."""

from __future__ import annotations

import contextlib
import gc
import os
import sys
import threading
from pathlib import Path

CLOCK_TICK_S = 1.0 / os.sysconf("SC_CLK_TCK")
"""the unit of /proc's CPU times [s]"""


class _Counter:
    """A procfs counter read through a descriptor kept open: a read costs microseconds, so the
    loop reads one on every block. Reads 0 where the file is missing (not Linux)."""

    path = ""

    def __init__(self, path: str | None = None) -> None:
        try:
            self._fd: int | None = os.open(path or self.path, os.O_RDONLY)
        except OSError:
            self._fd = None
        self._last = self.read_s()

    def _parse(self, head: bytes) -> float:
        raise NotImplementedError

    def read_s(self) -> float:
        if self._fd is None:
            return 0.0
        try:
            return self._parse(os.pread(self._fd, 128, 0))
        except (OSError, IndexError, ValueError):
            return 0.0

    def delta_s(self) -> float:
        """The counter's growth since the last call (or since it was opened) [s]."""
        now = self.read_s()
        d, self._last = now - self._last, now
        return d

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


class SchedClock(_Counter):
    """The calling thread's time runnable but waiting for a CPU [s] (its schedstat)."""

    def __init__(self) -> None:
        super().__init__(f"/proc/self/task/{threading.get_native_id()}/schedstat")

    def _parse(self, head: bytes) -> float:
        return int(head.split()[1]) * 1e-9


class StealClock(_Counter):
    """The time the hypervisor took this machine's CPUs away from it, summed over its CPUs [s]
    (``steal`` in /proc/stat, in ticks of 10 ms; 0 on bare metal). A virtual machine's CPU that
    the host does not run stops every thread on it, a real-time one too, and the guest's own
    scheduler sees none of it: the thread was neither running nor waiting for a CPU."""

    path = "/proc/stat"

    def _parse(self, head: bytes) -> float:
        return int(head.split(b"\n", 1)[0].split()[8]) * CLOCK_TICK_S


def name_thread(name: str) -> None:
    """Give the calling thread an OS name (``top -H``, py-spy and /proc show it)."""
    with contextlib.suppress(AttributeError):  # no C library, or no prctl
        _LIBC.prctl(15, name.encode()[:15], 0, 0, 0)  # PR_SET_NAME


RT_PRIORITY = 10
"""SCHED_FIFO priority of the paced loop thread (1-99; low: kernel threads stay above it)"""
RT_PRIORITY_HELPERS = 5
"""SCHED_FIFO priority of the loop process's other threads (command reader, sender): above
every normal thread, so none of them holds the loop's interpreter lock while a browser runs,
and below the loop"""


def set_realtime(priority: int | None) -> str:
    """Put the calling thread in the real-time class (SCHED_FIFO at ``priority``), as a control
    loop on a lab PC runs, or back in the normal class (None); returns what it runs under now.
    Threads it starts later inherit the class. Needs root or CAP_SYS_NICE; refused elsewhere,
    and then said so. The kernel's real-time throttling (95 % of each second) keeps a runaway
    thread from freezing the machine."""
    try:
        if priority is not None:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        else:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (OSError, AttributeError) as exc:
        return f"normal (real-time refused: {exc.strerror if isinstance(exc, OSError) else exc})"
    return f"real-time (SCHED_FIFO {priority})" if priority is not None else "normal"


def _libc():
    """The C library, or None where it cannot be loaded."""
    import ctypes
    import ctypes.util

    try:
        return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    except OSError:
        return None


_LIBC = _libc()
_TRIM = getattr(_LIBC, "malloc_trim", None)  # glibc's; not in musl or macOS
_M_ARENA_MAX = -8
"""mallopt's parameter for the most arenas (glibc's malloc.h)"""
_M_MMAP_THRESHOLD = -3
"""mallopt's parameter for the size from which an allocation is mapped on its own (malloc.h)"""


def limit_arenas(n: int = 2) -> bool:
    """At most ``n`` glibc malloc arenas in this process from now on, and in the processes it
    starts (``MALLOC_ARENA_MAX``, read when they start). By default glibc gives each thread that
    contends for the heap an arena of its own, up to 8 per CPU, and memory freed in one is kept
    mapped for that one: the server's pool threads (uvicorn's, viser's) spread a churn of
    websocket frames over many. False where the C library has no ``mallopt``."""
    os.environ.setdefault("MALLOC_ARENA_MAX", str(n))
    mallopt = getattr(_LIBC, "mallopt", None)
    return bool(mallopt is not None and mallopt(_M_ARENA_MAX, n))


def fix_mmap_threshold(nbytes: int = 1 << 20) -> bool:
    """Allocations of ``nbytes`` or more get pages of their own (mmap), handed back to the kernel
    when freed, from now on. glibc starts at 128 KiB but raises the threshold each time such a
    block is freed, up to 32 MiB: after that a diagnosis's result or a recording read back (tens
    of MB of arrays) comes from the heap, and the heap keeps the space, so RSS swings by tens of
    MB. A fixed threshold also ends that adjustment. False where there is no ``mallopt``."""
    mallopt = getattr(_LIBC, "mallopt", None)
    return bool(mallopt is not None and mallopt(_M_MMAP_THRESHOLD, int(nbytes)))


def trim_heap() -> bool:
    """Hand the heap's free pages back to the kernel (glibc's ``malloc_trim(0)``); False where
    the C library cannot. The server's websocket churn frees megabytes a minute that glibc's
    arenas keep mapped: without this the process's RSS creeps up although nothing leaks (the
    interpreter's traced allocations stay flat)."""
    if _TRIM is None:
        return False
    _TRIM(0)
    return True


def freeze_heap() -> None:
    """Collect once, then move every object alive now out of the cyclic collector's reach
    (``gc.freeze``). What a process imports (torch, numba, pydantic, viser: some 200 000
    objects) is alive for good, yet each full collection walked it all, tens of milliseconds
    taken by whichever thread happened to allocate, the loop's included; frozen, a full
    collection walks only what was made since."""
    gc.collect()
    gc.freeze()


def freeze_after_full_collections() -> None:
    """After every full collection, freeze its survivors too (for the loop's process): a full
    collection then walks only what was made since the last one, since what the first blocks
    load (numba's typing modules) would otherwise make each full collection cost the loop's own
    thread tens of milliseconds (``late_block`` events with ``other_ms`` of that size). The
    price: an object that survives a full collection and later dies in a reference cycle is
    never freed; the loop process makes its per-block objects and drops them long before."""

    def frozen(phase: str, info: dict) -> None:
        if phase == "stop" and info["generation"] == 2:
            gc.freeze()

    gc.callbacks.append(frozen)


MEMORY_TOP = 15
"""places listed by :func:`report_memory_growth`"""
TRACE_FRAMES = 6
"""traceback depth of the traces :func:`report_memory_growth` starts"""


_SNAPSHOTS: list = []  # the last report's snapshot: the signal handler has no object to keep it on
REPORT_HEADS = ("tracemalloc: held since the start", "tracemalloc: grown since the last report")
"""the first line of each report of :func:`report_memory_growth` (the second, the later ones)"""


def report_memory_growth(signum=None, frame=None) -> None:
    """A SIGUSR2 handler (``kill -USR2 PID``; ``stribeck soak --trace-memory`` sends it): the
    first call starts tracemalloc (TRACE_FRAMES deep); the second writes to stderr the MEMORY_TOP
    places (file:line, innermost first) whose memory allocated since that start is still held,
    one ``tracemalloc:`` line each, then the traced total; each later call writes where the held
    memory grew since the call before (what a process at its working size keeps adding).
    Started once the server is warm, the traces hold only what it kept since: the snapshot stays
    small, and the allocations made before the start cost nothing. Memory that RSS holds and
    these lines do not show is outside Python's allocators (a C library's) or free space the
    heap keeps."""
    import tracemalloc

    if not tracemalloc.is_tracing():
        tracemalloc.start(TRACE_FRAMES)
        print("tracemalloc: started", file=sys.stderr, flush=True)
        return
    snap = tracemalloc.take_snapshot().filter_traces([tracemalloc.Filter(False, tracemalloc.__file__)])
    stats = snap.compare_to(_SNAPSHOTS[-1], "traceback") if _SNAPSHOTS else snap.statistics("traceback")
    print(REPORT_HEADS[bool(_SNAPSHOTS)], file=sys.stderr, flush=True)
    _SNAPSHOTS[:] = [snap]
    for stat in stats[:MEMORY_TOP]:
        where = " <- ".join(f"{Path(f.filename).name}:{f.lineno}" for f in reversed(stat.traceback[-4:]))
        size, count = getattr(stat, "size_diff", stat.size), getattr(stat, "count_diff", stat.count)
        print(f"tracemalloc: {size / 2**20:+.2f} MB ({count:+d} blocks) {where}", file=sys.stderr, flush=True)
    now, peak = tracemalloc.get_traced_memory()
    print(f"tracemalloc: traced {now / 2**20:.1f} MB now, {peak / 2**20:.1f} MB at peak", file=sys.stderr, flush=True)
