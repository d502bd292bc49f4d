"""The diagnosis in a process of its own, for servers: it is CPU-bound Python for seconds, and
in the server's process it would take the interpreter lock from the real-time loop thread.

:func:`diagnose_file` starts a spawned process, relays its progress and returns its result.
"""

from __future__ import annotations

import contextlib
import math
import multiprocessing as mp
import os
import threading
import time
from pathlib import Path

import numpy as np

from stribeck.core.errors import DataError, StribeckError
from stribeck.core.proc import die_with_parent

WORKER_NICE = 10
"""the diagnosis process's nice value: it yields the CPU to the loop and the web threads"""


def _child_conn(path: str, out, report_dir: str | None) -> None:
    """The diagnosis process: its messages go up the pipe ``out`` (a Connection)."""
    die_with_parent()  # a killed server (or CLI) takes its diagnosis with it
    # tqdm's default lock is a multiprocessing RLock, registered with the server's resource
    # tracker: a worker stopped mid-job left it there ("leaked semaphore" at the server's stop).
    # The bars here are never shown; a thread lock serves them.
    from tqdm import tqdm

    tqdm.set_lock(threading.RLock())
    with contextlib.suppress(OSError):
        os.nice(WORKER_NICE)
    try:
        from stribeck.core.diagnosis.data import load
        from stribeck.core.diagnosis.pipeline import diagnose

        doc = diagnose(load(path), progress=lambda f, s: out.send(("progress", f, s)), keep_series=True)
        if report_dir is not None:
            from stribeck.core.diagnosis.report import write_report

            out.send(("progress", 1.0, "drawing the figures"))
            try:
                doc["report"] = str(write_report(doc, doc["_series"], report_dir))
            except Exception as exc:  # the diagnosis stands without its figures
                doc["report_error"] = f"{type(exc).__name__}: {exc}"
        doc["_plot"] = plot_series(doc.pop("_series"))
        out.send(("done", doc))
    except StribeckError as exc:
        out.send(("refused", str(exc)))
    except Exception as exc:  # reported to the parent, which logs it
        out.send(("failed", f"{type(exc).__name__}: {exc}"))
    finally:
        out.close()


PLOT_POINTS = 4000
"""samples per curve of the Diagnose tab's plots"""


def plot_series(series: dict, points: int = PLOT_POINTS) -> dict:
    """What the Diagnose tab draws of a diagnosis's signals (``diagnose(keep_series=True)``),
    about ``points`` samples a curve: ``residual`` (t [s], current residual [A] before and after
    the found effects, standstill left out as in the metric) and ``loop`` (t [s], the measured
    velocity and the closed loop re-simulated before and after [rps]), each None where the
    diagnosis has no such signals. The worker sends these instead of the full signals (MB a
    job): unpickled in the server, their arrays stayed in its heap."""
    t, u, nom = series.get("t"), series.get("u"), series.get("u_nominal")
    if t is None or u is None or nom is None:
        return {"residual": None, "loop": None}
    moving = series.get("moving")
    idx = np.arange(len(t)) if moving is None else np.flatnonzero(moving)
    idx = idx[:: max(1, math.ceil(len(idx) / points))]
    after = series.get("u_after", nom)
    residual = tuple(np.array(a, dtype=float) for a in (t[idx], u[idx] - nom[idx], u[idx] - after[idx]))
    sims = series.get("omega_sim_before"), series.get("omega_sim_after")
    loop = None
    if sims[0] is not None and sims[1] is not None and series.get("omega") is not None:
        n = min(len(t), len(sims[0]), len(sims[1]))
        k = max(1, math.ceil(n / points))
        loop = tuple(np.array(a[:n:k], dtype=float) for a in (t, series["omega"], *sims))
    return {"residual": residual, "loop": loop}


def diagnose_file(
    path: Path,
    progress=None,
    cancelled=lambda: False,
    timeout_s: float = 600.0,
    report_dir: Path | None = None,
    started=None,
) -> dict:
    """The diagnosis of the recording at ``path`` (with ``_plot``, its :func:`plot_series`; with
    ``report_dir`` also its report written there, ``doc["report"]`` the index), run in a spawned
    process (``started(pid)`` is told its process id).
    Raises DataError for a recording the diagnosis refuses, RuntimeError if it fails, is
    cancelled or takes longer than ``timeout_s``."""
    ctx = mp.get_context("spawn")
    # a pipe, not a Queue: a Queue's three semaphores outlived a worker killed mid-job (the
    # resource tracker's "leaked semaphore" at the server's stop), and a pipe says EOF at once
    # when the worker dies
    reader, writer = ctx.Pipe(duplex=False)
    p = ctx.Process(
        target=_child_conn,
        args=(str(path), writer, None if report_dir is None else str(report_dir)),
        name="stribeck-diagnose",
        daemon=True,
    )
    try:
        p.start()
    finally:
        writer.close()  # the child holds its own copy
    if started is not None:
        started(p.pid)
    t_end = time.monotonic() + timeout_s
    try:
        while True:
            if cancelled():
                raise RuntimeError("cancelled")
            if not reader.poll(0.2):
                if time.monotonic() > t_end:
                    raise RuntimeError(f"the diagnosis took longer than {timeout_s:.0f} s")
                continue
            try:
                msg = reader.recv()
            except EOFError:  # the worker is gone without its answer
                p.join(timeout=5)
                code = p.exitcode
                how = f"was killed (signal {-code})" if code is not None and code < 0 else f"exited ({code})"
                raise RuntimeError(f"the diagnosis process {how} without a result") from None
            if msg[0] == "progress":
                if progress is not None:
                    progress(msg[1], msg[2])
            elif msg[0] == "done":
                return msg[1]
            elif msg[0] == "refused":
                raise DataError(msg[1])
            else:
                raise RuntimeError(msg[1])
    finally:
        reader.close()
        if p.is_alive():
            p.terminate()
        p.join(timeout=5)
        if p.exitcode is not None:
            p.close()
