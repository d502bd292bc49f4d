"""What a process tree costs, from /proc (Linux): CPU time per process and per thread, and the
time each thread spent runnable but waiting for a CPU (``schedstat``). For the benchmarks: they
tell the interpreter lock (a thread on a CPU, the loop still late) from the scheduler (the
loop's thread waiting for a CPU)."""

from __future__ import annotations

import contextlib
import gc
import os
import sys
import threading
from pathlib import Path

_TICK_S = 1.0 / os.sysconf("SC_CLK_TCK")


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
        return int(head.split(b"\n", 1)[0].split()[8]) * _TICK_S


def tree(pid: int) -> list[int]:
    """``pid`` and all its descendants."""
    children: dict[int, list[int]] = {}
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                ppid = int((p / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(p.name))
    out, todo = [], [pid]
    while todo:
        q = todo.pop()
        out.append(q)
        todo += children.get(q, [])
    return out


def cpu_s(pids: list[int]) -> float:
    """User + system CPU time of these processes so far [s] (processes gone count 0)."""
    total = 0.0
    for pid in pids:
        try:
            f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        total += (int(f[11]) + int(f[12])) * _TICK_S
    return total


def threads(pids: list[int]) -> dict[tuple[int, int], tuple[str, float, float]]:
    """(pid, tid) -> (thread name, CPU time [s], time runnable but waiting for a CPU [s])."""
    out = {}
    for pid in pids:
        for t in Path(f"/proc/{pid}/task").glob("*"):
            try:
                run_ns, wait_ns, _ = (int(x) for x in (t / "schedstat").read_text().split())
                name = (t / "comm").read_text().strip()
            except (OSError, ValueError):
                continue
            out[(pid, int(t.name))] = (name, run_ns * 1e-9, wait_ns * 1e-9)
    return out


def name_thread(name: str) -> None:
    """Give the calling thread an OS name (``top -H``, py-spy and :func:`threads` show it)."""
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
_M_MMAP_THRESHOLD = -3
"""mallopt's parameter for the most arenas (glibc's malloc.h)"""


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
    of MB of arrays) comes from the heap, and the heap keeps the space (the soak's RSS swung by
    10-40 MB). A fixed threshold also ends that adjustment. False where there is no ``mallopt``."""
    mallopt = getattr(_LIBC, "mallopt", None)
    return bool(mallopt is not None and mallopt(_M_MMAP_THRESHOLD, int(nbytes)))


def trim_heap() -> bool:
    """Hand the heap's free pages back to the kernel (glibc's ``malloc_trim(0)``); False where
    the C library cannot. The server's websocket churn frees megabytes a minute that glibc's
    arenas keep mapped: without this the process's RSS creeps up although nothing leaks (the
    interpreter's traced allocations stay flat; see the README's soak)."""
    if _TRIM is None:
        return False
    _TRIM(0)
    return True


def freeze_heap() -> None:
    """Collect once, then move every object alive now out of the cyclic collector's reach
    (``gc.freeze``). What a process imports (torch, numba, pydantic, viser: 200 000 objects)
    is alive for good, yet each full collection walked it all: 60-200 ms, taken by whichever
    thread happened to allocate, the loop's included. The rare 20-93 ms late blocks of
    bench-server were these; frozen, a full collection walks only what was made since."""
    gc.collect()
    gc.freeze()


def freeze_after_full_collections() -> None:
    """After every full collection, freeze its survivors too (for the loop's process): a full
    collection then walks only what was made since the last one. What the first blocks load
    (numba's typing modules, 70 000 objects) made each full collection 20-40 ms again, taken
    by the loop's own thread (``late_block`` events with ``other_ms`` of that size). The price:
    an object that survives a full collection and later dies in a reference cycle is never
    freed; the loop process makes its per-block objects and drops them long before."""

    def frozen(phase: str, info: dict) -> None:
        if phase == "stop" and info["generation"] == 2:
            gc.freeze()

    gc.callbacks.append(frozen)


MEMORY_TOP = 15
"""places listed by :func:`report_memory_growth`"""
TRACE_FRAMES = 6
"""traceback depth of the traces :func:`report_memory_growth` starts"""


_SNAPSHOTS: list = []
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
