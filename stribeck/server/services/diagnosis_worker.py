"""The diagnosis in a process of its own, for servers: it is CPU-bound Python for seconds, and
in the server's process it would take the interpreter lock from the real-time loop thread.

:func:`diagnose_file` starts a spawned process, relays its progress and returns its result.
The two sides talk in the messages of :mod:`stribeck.server.messages` (the diagnosis worker's
section).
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

from stribeck.core.diagnosis.result import Series
from stribeck.core.errors import DataError, StribeckError
from stribeck.core.proc import die_with_parent, one_math_thread
from stribeck.server.messages import (
    DiagnosisDone,
    DiagnosisFailed,
    DiagnosisOut,
    DiagnosisProgress,
    DiagnosisRefused,
    DiagnosisRequest,
    PlotSeries,
)

WORKER_NICE = 10
"""the diagnosis process's nice value: it yields the CPU to the loop and the web threads"""
PLOT_POINTS = 4000
"""samples per curve of the Diagnose tab's plots"""


def plot_series(series: Series | None, points: int = PLOT_POINTS) -> PlotSeries:
    """What the Diagnose tab draws of a diagnosis's signals (``diagnose(keep_series=True)``),
    about ``points`` samples a curve: the current residual before and after the found effects,
    standstill left out as in the metric, and the closed loop re-simulated before and after.
    The worker sends these instead of the full signals (MB a job): unpickled in the server,
    their arrays stayed in its heap."""
    if series is None:
        return PlotSeries()
    t, u, nom = series.t, series.u, series.u_nominal
    idx = np.flatnonzero(series.moving)
    idx = idx[:: max(1, math.ceil(len(idx) / points))]
    after = series.u_after
    residual = tuple(np.array(a, dtype=float) for a in (t[idx], u[idx] - nom[idx], u[idx] - after[idx]))
    sims = series.omega_sim_before, series.omega_sim_after
    loop = None
    if sims[0] is not None and sims[1] is not None:
        n = min(len(t), len(sims[0]), len(sims[1]))
        k = max(1, math.ceil(n / points))
        loop = tuple(np.array(a[:n:k], dtype=float) for a in (t, series.omega, *sims))
    return PlotSeries(residual, loop)


def _diagnosis(request: DiagnosisRequest, say) -> DiagnosisDone:
    """The diagnosis of the request's recording, its report written where asked."""
    from stribeck.core.diagnosis.data import load
    from stribeck.core.diagnosis.pipeline import diagnose

    diagnosis = diagnose(load(request.path), progress=say, keep_series=True)
    doc, report = diagnosis.to_json(), None
    if request.report_dir is not None:
        from stribeck.core.diagnosis.report import write_report

        say(1.0, "drawing the figures")
        try:
            report = str(write_report(doc, diagnosis.series, request.report_dir))
        except Exception as exc:  # the diagnosis stands without its figures
            doc["report_error"] = f"{type(exc).__name__}: {exc}"
    return DiagnosisDone(doc, plot_series(diagnosis.series), report)


def _child(request: DiagnosisRequest, out) -> None:
    """The diagnosis process: its messages go up the pipe ``out`` (a Connection)."""
    die_with_parent()  # a killed server (or CLI) takes its diagnosis with it
    # tqdm's default lock is a multiprocessing RLock, registered with the server's resource
    # tracker: a worker stopped mid-job left it there ("leaked semaphore" at the server's stop).
    # The bars here are never shown; a thread lock serves them.
    from tqdm import tqdm

    tqdm.set_lock(threading.RLock())
    with contextlib.suppress(OSError):
        os.nice(WORKER_NICE)
    one_math_thread()  # a second BLAS thread made it no faster, and its spinning took CPU from the loop
    try:
        out.send(_diagnosis(request, lambda f, s: out.send(DiagnosisProgress(f, s))))
    except StribeckError as exc:
        out.send(DiagnosisRefused(str(exc)))
    except Exception as exc:  # reported to the parent, which logs it
        out.send(DiagnosisFailed(f"{type(exc).__name__}: {exc}"))
    finally:
        out.close()


def _start(request: DiagnosisRequest):
    """The worker process, started, and the end of its pipe that reads its messages."""
    ctx = mp.get_context("spawn")
    # a pipe, not a Queue: a Queue's three semaphores outlived a worker killed mid-job (the
    # resource tracker's "leaked semaphore" at the server's stop), and a pipe says EOF at once
    # when the worker dies
    reader, writer = ctx.Pipe(duplex=False)
    p = ctx.Process(target=_child, args=(request, writer), name="stribeck-diagnose", daemon=True)
    try:
        p.start()
    finally:
        writer.close()  # the child holds its own copy
    return p, reader


def _next(p, reader, cancelled, t_end: float, timeout_s: float) -> DiagnosisOut:
    """The worker's next message; RuntimeError when cancelled, late or gone without one."""
    while True:
        if cancelled():
            raise RuntimeError("cancelled")
        if reader.poll(0.2):
            break
        if time.monotonic() > t_end:
            raise RuntimeError(f"the diagnosis took longer than {timeout_s:.0f} s")
    try:
        return reader.recv()
    except EOFError:  # the worker is gone without its answer
        p.join(timeout=5)
        code = p.exitcode
        how = f"was killed (signal {-code})" if code is not None and code < 0 else f"exited ({code})"
        raise RuntimeError(f"the diagnosis process {how} without a result") from None


def diagnose_file(
    path: Path,
    progress=None,
    cancelled=lambda: False,
    timeout_s: float = 600.0,
    report_dir: Path | None = None,
    started=None,
) -> DiagnosisDone:
    """The diagnosis of the recording at ``path`` (with ``report_dir`` also its report written
    there), run in a spawned process (``started(pid)`` is told its process id).
    Raises DataError for a recording the diagnosis refuses, RuntimeError if it fails, is
    cancelled or takes longer than ``timeout_s``."""
    p, reader = _start(DiagnosisRequest(str(path), None if report_dir is None else str(report_dir)))
    if started is not None:
        started(p.pid)
    t_end = time.monotonic() + timeout_s
    try:
        while True:
            match _next(p, reader, cancelled, t_end, timeout_s):
                case DiagnosisProgress(fraction=fraction, text=text):
                    if progress is not None:
                        progress(fraction, text)
                case DiagnosisDone() as done:
                    return done
                case DiagnosisRefused(reason=reason):
                    raise DataError(reason)
                case DiagnosisFailed(reason=reason):
                    raise RuntimeError(reason)
                case other:
                    raise RuntimeError(f"the diagnosis process sent a {type(other).__name__}")
    finally:
        reader.close()
        if p.is_alive():
            p.terminate()
        p.join(timeout=5)
        if p.exitcode is not None:
            p.close()
