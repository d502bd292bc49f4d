"""What a process tree costs, from /proc (Linux): CPU time per process and per thread, and the
time each thread spent runnable but waiting for a CPU (``schedstat``). For the benchmarks: they
tell the interpreter lock (a thread on a CPU, the loop still late) from the scheduler (the
loop's thread waiting for a CPU). The clocks the loop itself reads on every block are in
:mod:`stribeck.server.realtime`."""

from __future__ import annotations

from pathlib import Path

from stribeck.server.realtime import CLOCK_TICK_S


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
        total += (int(f[11]) + int(f[12])) * CLOCK_TICK_S
    return total


def rss_bytes(pids: list[int]) -> int:
    """The resident memory of these processes [bytes] (processes gone count 0)."""
    total = 0
    for pid in pids:
        try:
            status = Path(f"/proc/{pid}/status").read_text()
        except OSError:
            continue
        total += sum(int(line.split()[1]) * 1024 for line in status.splitlines() if line.startswith("VmRSS:"))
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
