"""``stribeck soak [--minutes 60] [--seed 0]``: the server at real time for a long while, with
what a lab day brings: 10 websocket clients that connect and drop at random, one panel
browser (where chromium is installed), a capture armed every 10 s, a parameter change at
50 Hz, a diagnosis job every 5 minutes. Per minute and in total: RSS, descriptors and
threads of the server's process, the RSS of its children, its child processes (counted
between diagnosis jobs), loop lateness p99 over every block, captures written and
readable, samples lost."""

from __future__ import annotations

import collections
import contextlib
import math
import os
import random
import re
import signal
import tempfile
import threading
import time
from pathlib import Path

import httpx
import numpy as np

from stribeck.bench import procstat
from stribeck.bench.soak_load import (
    CAPTURE_EVERY_S,
    CLIENTS,
    DIAGNOSIS_EVERY_S,
    PARAMS_HZ,
    Clients,
    diagnosable,
    start_load,
)
from stribeck.bench.subprocess_server import CHROMIUM, serve_process
from stribeck.core.errors import StribeckError
from stribeck.server.capture.engine import FINISHED
from stribeck.server.realtime import REPORT_HEADS

TARGETS = {"rss_growth": 0.05, "lateness_p99_ms": 2.0, "lateness_p99_with_diagnosis_ms": 5.0}


def _proc(pid: int) -> dict:
    """RSS [bytes], open descriptors other than sockets (the clients' come and go), sockets,
    and threads of one process (zeros if it is gone)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
        rss = next(int(line.split()[1]) * 1024 for line in status.splitlines() if line.startswith("VmRSS:"))
        threads = next(int(line.split()[1]) for line in status.splitlines() if line.startswith("Threads:"))
        links = []
        for fd in Path(f"/proc/{pid}/fd").iterdir():
            try:
                links.append(os.readlink(fd))
            except OSError:  # closed meanwhile
                continue
    except (OSError, StopIteration):
        return {"rss": 0, "fds": 0, "sockets": 0, "threads": 0}
    sockets = sum(link.startswith("socket:") for link in links)
    return {"rss": rss, "fds": len(links) - sockets, "sockets": sockets, "threads": threads}


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


@contextlib.contextmanager
def _stacks_on_timeout(srv):
    """A request of the soak that times out is a finding: the server writes every thread's
    stack to its log (SIGUSR1, faulthandler) before the soak ends with the log's path."""
    try:
        yield
    except httpx.TimeoutException as exc:
        with contextlib.suppress(ProcessLookupError):
            os.kill(srv.proc.pid, signal.SIGUSR1)
        time.sleep(1.0)
        raise StribeckError(
            f"the server did not answer within the soak's timeout ({exc!r}); the stacks of its threads "
            f"are in {srv.folder / 'server.log'}"
        ) from exc


def thread_kinds(log: Path, pid: int, wait_s: float = 1.0) -> dict[str, int]:
    """What the Python threads of process ``pid`` are running, counted by kind: the process writes
    every thread's stack to ``log`` on SIGUSR1 (faulthandler, as ``stribeck serve`` registers it),
    and a thread's kind is its outermost frame outside ``threading.py`` (``file:function``).
    Threads that no Python code runs on (numba's, torch's) do not show."""
    start = log.stat().st_size if log.exists() else 0
    with contextlib.suppress(ProcessLookupError):
        os.kill(pid, signal.SIGUSR1)
    time.sleep(wait_s)
    with open(log, errors="replace") as f:
        f.seek(start)
        text = f.read()
    kinds: collections.Counter = collections.Counter()
    for block in re.split(r"\n(?=(?:Current thread|Thread) 0x)", text):
        frames = re.findall(r'File "([^"]+)", line \d+ in (\S+)', block)
        mine = [(Path(f).name, fn) for f, fn in frames if not f.endswith("threading.py")]
        if frames:
            name, fn = mine[-1] if mine else (Path(frames[-1][0]).name, frames[-1][1])
            kinds[f"{name}:{fn}"] += 1
    return dict(kinds)


def _memory_growth(srv, wait_s: float = 300.0) -> list[str]:
    """Ask a server that traces its memory (a first SIGUSR2 started it) what it kept since the
    start (SIGUSR2 again, ``realtime.report_memory_growth``) and return the lines it wrote to its
    log."""
    log = srv.folder / "server.log"
    before = log.read_text(errors="replace").count("tracemalloc: traced")
    os.kill(srv.proc.pid, signal.SIGUSR2)
    deadline = time.monotonic() + wait_s
    while time.monotonic() < deadline:
        text = log.read_text(errors="replace")
        if text.count("tracemalloc: traced") > before:
            lines = [ln for ln in text.splitlines() if ln.startswith("tracemalloc:")]
            head = max(i for i, ln in enumerate(lines) if ln.startswith(REPORT_HEADS))
            return lines[head + 1 :]
        time.sleep(0.5)
    return ["tracemalloc: no answer from the server"]


def _job_running(http, base: str, jobs: list[int]) -> bool:
    """Whether the newest diagnosis job still waits or runs."""
    return any(http.get(f"{base}/api/diagnoses/{j}").json()["state"] in ("queued", "running") for j in jobs[-1:])


class _Run:
    """One soak's bookkeeping against a running server ``srv``: the captures and diagnosis jobs
    it arms, what it read back, and one row of measurements per minute."""

    def __init__(self, srv, http, folder: Path, diag: str) -> None:
        self.srv, self.http, self.base, self.folder, self.diag = srv, http, srv.base, folder, diag
        self.rows: list[dict] = []
        self.checked: set[str] = set()
        self.unreadable: list[str] = []
        self.captures = self.lost = 0
        self.t_start = time.monotonic()
        self.next_capture = self.next_diag = self.t_start
        self.blocks0 = http.get(f"{self.base}/api/state").json()["blocks"]
        self.jobs: list[int] = []

    def run(self, minutes: float, trace_memory: bool, progress) -> dict:
        """Minute by minute for ``minutes`` [min]; returns what the memory trace found (nothing
        without ``trace_memory``)."""
        memory = {}
        for minute in range(1, int(np.ceil(minutes)) + 1):
            diag_in_minute = self._load_until(self.t_start + 60.0 * min(minute, minutes))
            row = self._measure(minute, diag_in_minute)
            if trace_memory and minute == 1:
                os.kill(self.srv.proc.pid, signal.SIGUSR2)  # tracing starts
            if trace_memory and minute == max(2, math.ceil(minutes / 2)):
                memory["memory_held_at_half_time"] = _memory_growth(self.srv)
            self.rows.append(row)
            progress(_row(row))
        if trace_memory:
            memory["memory_growth"] = _memory_growth(self.srv)
        return memory

    def _load_until(self, end: float) -> bool:
        """Arm the captures and the diagnosis jobs on their schedule until ``end`` (monotonic
        [s]); whether a diagnosis ran meanwhile."""
        diag_in_minute = False
        while (now := time.monotonic()) < end:
            if now >= self.next_capture:
                self.http.post(
                    f"{self.base}/api/captures",
                    json={"signals": ["omega", "omega_ref", "u", "x"], "length_s": 2.0, "label": "soak"},
                ).raise_for_status()
                self.next_capture += CAPTURE_EVERY_S
            if now >= self.next_diag:
                job = self.http.post(f"{self.base}/api/diagnoses", json={"recording": self.diag}).json()
                self.jobs.append(job["id"])
                self.next_diag += DIAGNOSIS_EVERY_S
                diag_in_minute = True
            diag_in_minute = diag_in_minute or _job_running(self.http, self.base, self.jobs)
            time.sleep(0.5)
        return diag_in_minute

    def _measure(self, minute: int, diag_in_minute: bool) -> dict:
        """The minute's row: the server's process and children, lateness, captures."""
        st = self.http.get(f"{self.base}/api/state").json()
        lat = self.http.get(f"{self.base}/api/loop/lateness", params={"blocks": st["blocks"] - self.blocks0}).json()
        self.blocks0 = st["blocks"]
        self._check_captures(st["captures"])
        pid = self.srv.proc.pid
        children = [p for p in procstat.tree(pid) if p != pid]
        server = _proc(pid)
        busy = _job_running(self.http, self.base, self.jobs)
        row = {
            "minute": minute,
            "rss_mb": server["rss"] / 2**20,
            "fds": server["fds"],
            "sockets": server["sockets"],
            "threads": server["threads"],
            "children_rss_mb": sum(_proc(p)["rss"] for p in children) / 2**20,
            "children": None if busy else len(children),
            "lateness_p99_ms": lat.get("p99_ms"),
            "lateness_max_ms": lat.get("max_ms"),
            "lateness_max_without_steal_ms": lat.get("max_ms_without_steal"),
            "host_steal_ms_per_s": lat.get("steal_ms", 0.0) / 60.0,
            "diagnosis": diag_in_minute,
            "captures": self.captures,
            "unreadable": len(self.unreadable),
            "samples_lost": self.lost,
            "writer_restarts": st["writer_restarts"],
        }
        # what the threads are, at the first minute and whenever their number changes
        if minute == 1 or row["threads"] != self.rows[-1]["threads"]:
            row["thread_kinds"] = thread_kinds(self.srv.folder / "server.log", pid)
        return row

    def _check_captures(self, captures: list[dict]) -> None:
        """Count the captures finished since the last look and read back each of their recordings."""
        for c in captures:
            if c["state"] in FINISHED and c["id"] not in self.checked:
                self.checked.add(c["id"])
                self.captures += 1
                self.lost += c["samples_lost"]
                for name in c["recordings"]:
                    self._read_back(self.folder / "recordings" / name)

    def _read_back(self, path: Path) -> None:
        from stribeck.core.errors import DataError
        from stribeck.core.recording.mcap_read import read_recording

        try:
            read_recording(path)
        except DataError:
            self.unreadable.append(path.name)
        path.unlink(missing_ok=True)  # keep the folder small


def soak(
    minutes: float = 60.0, seed: int = 0, browser: bool = True, progress=print, trace_memory: bool = False
) -> dict:
    """The soak (see the module); ``trace_memory``: the server traces its memory from the first
    minute (tracemalloc), says at half time what it allocated since and still holds
    (``memory_held_at_half_time``), and at the end where that grew in the second half
    (``memory_growth``)."""
    if threading.current_thread() is threading.main_thread():  # a SIGTERM stops the server too
        signal.signal(signal.SIGTERM, _interrupt)
    rng = random.Random(seed)
    folder = Path(tempfile.mkdtemp(prefix="stribeck-soak-"))
    diag = diagnosable(folder / "recordings")
    use_browser = browser and Path(CHROMIUM).exists()
    stop = threading.Event()
    http = httpx.Client(timeout=60)  # a loaded machine answers slowly; a slow answer is not the soak's end
    with serve_process(panel=use_browser, folder=folder) as srv, http, _stacks_on_timeout(srv):
        http.post(f"{srv.base}/api/mode", json={"mode": "track", "controller": "nfl"}).raise_for_status()
        workers, ready = start_load(srv, rng, stop, use_browser)
        try:
            if use_browser and not ready.wait(180):
                raise StribeckError(
                    f"the soak's panel browser ({CHROMIUM}) did not connect to {srv.panel} within 180 s"
                )
            run = _Run(srv, http, folder, diag)
            memory = run.run(minutes, trace_memory, progress)
        finally:  # an error too ends the clients and the browser (its own session: no signal reaches it)
            stop.set()
            for w in workers:
                w.join(15)
        sessions = sum(w.sessions for w in workers if isinstance(w, Clients))
    return _summary(run.rows, sessions, run.unreadable, use_browser, minutes, seed) | memory


def _row(r: dict) -> str:
    kids = "busy" if r["children"] is None else str(r["children"])
    return (
        f"minute {r['minute']:3d}: RSS {r['rss_mb']:.1f} MB, {r['fds']} fds (+{r['sockets']} sockets), "
        f"{r['threads']} threads, children "
        f"{kids} ({r['children_rss_mb']:.0f} MB); lateness p99 {r['lateness_p99_ms']:.2f} ms (max "
        f"{r['lateness_max_ms']:.1f}, {_ms(r['lateness_max_without_steal_ms'])} away from the host's steal of "
        f"{r['host_steal_ms_per_s']:.1f} ms/s){' with a diagnosis' if r['diagnosis'] else ''}; "
        f"captures {r['captures']}, unreadable {r['unreadable']}, samples lost {r['samples_lost']}"
    ) + (f"; Python threads: {r['thread_kinds']}" if "thread_kinds" in r else "")


def _creep(rows: list[dict]) -> float | None:
    """The median RSS of the last ten minutes against that of minutes 2-11 (a leak creeps; the
    heap's give and take swings): None for a run shorter than 21 minutes."""
    if len(rows) < 21:
        return None
    early = float(np.median([r["rss_mb"] for r in rows[1:11]]))
    return float(np.median([r["rss_mb"] for r in rows[-10:]])) / early - 1.0


def _last_kinds(rows: list[dict]) -> dict | None:
    return next((r["thread_kinds"] for r in reversed(rows) if "thread_kinds" in r), None)


def _summary(rows: list[dict], sessions: int, unreadable: list[str], browser: bool, minutes: float, seed: int):
    first = rows[0]
    later = rows[1:] or rows
    rss_growth = (max(r["rss_mb"] for r in later) - first["rss_mb"]) / first["rss_mb"]
    kids = [r["children"] for r in rows if r["children"] is not None]
    quiet = [r["lateness_p99_ms"] for r in rows if not r["diagnosis"]]
    busy = [r["lateness_p99_ms"] for r in rows if r["diagnosis"]]
    out = {
        "minutes": minutes,
        "seed": seed,
        "browser": browser,
        "client_sessions": sessions,
        "per_minute": rows,
        "rss_growth_after_first_minute": rss_growth,
        "fds_first_last": (first["fds"], rows[-1]["fds"]),
        "threads_first_last": (first["threads"], rows[-1]["threads"]),
        "thread_kinds_first_last": (first.get("thread_kinds"), _last_kinds(rows)),
        "rss_creep": _creep(rows),
        "children_min_max": (min(kids), max(kids)) if kids else None,
        "lateness_p99_worst_quiet_ms": max(quiet) if quiet else None,
        "lateness_p99_worst_with_diagnosis_ms": max(busy) if busy else None,
        "captures": rows[-1]["captures"],
        "unreadable": unreadable,
        "samples_lost": rows[-1]["samples_lost"],
        "targets": TARGETS,
    }
    out["meets_targets"] = bool(
        rss_growth < TARGETS["rss_growth"]
        and max(r["fds"] for r in later) <= first["fds"]
        and max(r["threads"] for r in later) <= first["threads"]
        and (not kids or max(kids) <= kids[0])
        and (not quiet or max(quiet) < TARGETS["lateness_p99_ms"])
        and (not busy or max(busy) < TARGETS["lateness_p99_with_diagnosis_ms"])
        and not unreadable
        and out["samples_lost"] == 0
    )
    return out


def format_soak(d: dict) -> str:
    kids = d["children_min_max"]
    return (
        f"soak, {d['minutes']:g} min (seed {d['seed']}), {CLIENTS} websocket clients dropping at random "
        f"({d['client_sessions']} sessions), {'one browser' if d['browser'] else 'no browser'}, a capture every "
        f"{CAPTURE_EVERY_S:g} s, params at {PARAMS_HZ:g} Hz, a diagnosis every {DIAGNOSIS_EVERY_S / 60:g} min:\n"
        f"  RSS growth after the first minute {100 * d['rss_growth_after_first_minute']:.1f} % (target < 5 %); "
        f"descriptors other than sockets {d['fds_first_last'][0]} -> {d['fds_first_last'][1]}, "
        f"threads {d['threads_first_last'][0]} -> "
        f"{d['threads_first_last'][1]}, child processes between jobs {kids[0] if kids else '-'}.."
        f"{kids[1] if kids else '-'}\n"
        + (
            f"  RSS, median of the last ten minutes against minutes 2-11: {100 * d['rss_creep']:+.1f} %\n"
            if d.get("rss_creep") is not None
            else ""
        )
        + _kinds_text(d.get("thread_kinds_first_last"))
        + f"  lateness p99, worst minute: {_ms(d['lateness_p99_worst_quiet_ms'])} without a diagnosis (target < 2), "
        f"{_ms(d['lateness_p99_worst_with_diagnosis_ms'])} with one (target < 5)\n"
        f"  captures {d['captures']}, unreadable {len(d['unreadable'])}, samples lost {d['samples_lost']}; "
        f"targets met: {d['meets_targets']}"
        + "".join(f"\n  held at half time: {line}" for line in d.get("memory_held_at_half_time") or ())
        + "".join(f"\n  grown since: {line}" for line in d.get("memory_growth") or ())
    )


def _kinds_text(kinds) -> str:
    """The Python threads whose number changed between the first census and the last."""
    if not kinds or not kinds[0] or not kinds[1]:
        return ""
    a, b = kinds
    moved = {k: (a.get(k, 0), b.get(k, 0)) for k in set(a) | set(b) if a.get(k, 0) != b.get(k, 0)}
    if not moved:
        return f"  Python threads by kind: the same at the first census and the last ({sum(b.values())})\n"
    return (
        "  Python threads that changed: " + ", ".join(f"{k} {x} -> {y}" for k, (x, y) in sorted(moved.items())) + "\n"
    )


def _ms(v) -> str:
    return "-" if v is None else f"{v:.2f} ms"
