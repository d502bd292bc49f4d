"""What a process tree costs, from /proc (Linux): CPU time per process and per thread, and the
time each thread spent runnable but waiting for a CPU (``schedstat``). For the benchmarks: they
tell the interpreter lock (a thread on a CPU, the loop still late) from the scheduler (the
loop's thread waiting for a CPU)."""

from __future__ import annotations

import gc
import os
from pathlib import Path

_TICK_S = 1.0 / os.sysconf("SC_CLK_TCK")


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
    try:
        import ctypes

        ctypes.CDLL("libc.so.6").prctl(15, name.encode()[:15], 0, 0, 0)  # PR_SET_NAME
    except (OSError, AttributeError):
        pass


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


def _malloc_trim():
    """glibc's ``malloc_trim``, or None where the C library has none (musl, macOS)."""
    import ctypes
    import ctypes.util

    try:
        return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").malloc_trim
    except (OSError, AttributeError):
        return None


_TRIM = _malloc_trim()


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
