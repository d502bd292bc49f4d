"""Every typed message that crosses a thread or a process boundary in the server: frozen
dataclasses, one section per hand-off, dispatched by the receiver with ``match``."""

from __future__ import annotations

import concurrent.futures as cf
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stribeck.core.trace import Trace
from stribeck.server.state import LoopState

# --- the loop thread (callers -> the loop: commands; the loop -> callers: answers; trainer -> loop) ---


@dataclass(frozen=True, slots=True)
class Submitted:
    """A validated command (a model of :mod:`stribeck.server.commands`) on the loop's queue."""

    command: object
    future: cf.Future
    """resolves to :class:`Applied`, or raises ``CommandError``"""
    source: str
    """who sent it (rest, ws, panel): logged with parameter changes"""


@dataclass(frozen=True, slots=True)
class Applied:
    """What a submitted command's future resolves to."""

    applied_at_s: float
    """simulated time at which the command took effect [s]"""
    detail: dict


@dataclass(frozen=True, slots=True)
class EpochDone:
    """The training worker finished an epoch of Levenberg-Marquardt."""

    epoch: int
    sse: float
    """the epoch's sum of squared errors [A^2]"""


# --- the loop process and the hub (loop -> parent: blocks, state, answers, artifacts) ---
# The parent's command pipe carries LoopCommand and LoopStop. The child's pipe carries lists of
# LoopOut, in the order the loop made them: an answer comes after the block that applied its
# command. Inside the child, the loop thread hands its sender thread LoopPublished blocks and
# the very LoopArtifact and LoopAnswer messages that go on the pipe.


@dataclass(frozen=True, slots=True)
class LoopCommand:
    """Apply ``command`` (a validated command model); its answer comes back as a LoopAnswer with
    the same ``cid``."""

    cid: int
    command: object
    source: str
    """who sent it, as :class:`Submitted` says"""


@dataclass(frozen=True, slots=True)
class LoopStop:
    """Stop the loop, send the last answers, and exit."""


@dataclass(frozen=True, slots=True)
class LoopPublished:
    """A block as the loop thread published it in its own process, queued for the sender."""

    trace: Trace
    state: LoopState
    """the block's whole state snapshot"""


@dataclass(frozen=True, slots=True)
class StateUpdate:
    """A new state snapshot without the members named in ``same``: those are the very objects
    the last update carried, and the receiver takes them from the state it holds. The slow
    members (the capture list, the cycle history) are most of a state's pickled size and change
    far less often than 100 times a second."""

    values: LoopState
    same: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class LoopBlock:
    """The newest samples of one or more consecutive blocks, as one trace."""

    trace: Trace
    state: StateUpdate | None
    """the state after the last of them; None where it is the one sent last"""
    blocks_not_shown: int
    """blocks the child dropped for display so far [count]"""


@dataclass(frozen=True, slots=True)
class LoopLateness:
    """Each block paced since the last message: its lateness [s] and the CPU time the
    hypervisor took from the machine during it [s]."""

    late_s: tuple[float, ...]
    steal_s: tuple[float, ...]


@dataclass(frozen=True, slots=True)
class LoopArtifact:
    """A finished result (identification, training) under ``name``, replaced whole."""

    name: str
    value: object


@dataclass(frozen=True, slots=True)
class LoopAnswer:
    """The answer to LoopCommand ``cid``: its result where ``ok``, else the exception it raised."""

    cid: int
    ok: bool
    value: object


LoopIn = LoopCommand | LoopStop
"""what the command pipe carries"""
LoopOut = LoopBlock | LoopLateness | LoopArtifact | LoopAnswer
"""what each message of the child's pipe (a list) holds"""


# --- the capture writer process (engine -> writer, writer -> engine) ---
# Three queues: the data queue (bounded, in order: open, samples, params, events, close), the
# control queue (read first, ahead of the data: abort, recover, stop) and the results queue
# (one result per file the writer opens). ``cid`` is the engine's capture id.


@dataclass(frozen=True, slots=True)
class CaptureOpen:
    """Start the next file of capture ``cid``: written to ``final`` + ``.part``, renamed when
    complete."""

    cid: int
    final: Path
    signals: list[str]
    """the columns written besides ``t``"""
    metadata: dict
    """the file's recording metadata record"""
    attachment: dict | None
    """the parameters attachment (JSON)"""
    rate_hz: float
    """samples per second in the file (after decimation) [Hz]: sizes its chunks"""


@dataclass(frozen=True, slots=True)
class CaptureSamples:
    """Samples of the open file: ``t_ns`` simulated time [ns], ``columns`` named as the
    signals, at most ``ITEM_SAMPLES`` long (the data queue's bound is a bound on memory)."""

    cid: int
    t_ns: np.ndarray
    columns: dict[str, np.ndarray]


@dataclass(frozen=True, slots=True)
class CaptureParam:
    """A parameter change during the capture, at simulated time ``t_ns`` [ns]."""

    cid: int
    t_ns: int
    name: str
    old: object
    new: object
    who: str


@dataclass(frozen=True, slots=True)
class CaptureEvent:
    """An event (trigger, mode change, trip, ...) at simulated time ``t_ns`` [ns]."""

    cid: int
    t_ns: int
    kind: str
    detail: dict


@dataclass(frozen=True, slots=True)
class CaptureClose:
    """The open file has all its samples: finish it and rename it."""

    cid: int


@dataclass(frozen=True, slots=True)
class CaptureAbort:
    """End capture ``cid`` now (cancelled, or the engine failed it): its file is finished
    readable, with a ``capture_failed`` event saying ``reason``; its queued data is dropped."""

    cid: int
    reason: str


@dataclass(frozen=True, slots=True)
class CaptureRecover:
    """Recover ``part`` (left open by a writer that died) into ``final``; ``why`` is the
    reason the result gives."""

    cid: int
    part: Path
    final: Path
    why: str


@dataclass(frozen=True, slots=True)
class WriterStop:
    """Finish every open file readable (marked failed: the server stopped) and exit."""


@dataclass(frozen=True, slots=True)
class CaptureWritten:
    """The file ``recording`` (a name in the recordings folder) is complete."""

    cid: int
    recording: str


@dataclass(frozen=True, slots=True)
class CaptureFailed:
    """The file of capture ``cid`` ended early: what was kept (``recording``, readable, or
    None), or what is ``left`` on disk when nothing readable could be made."""

    cid: int
    reason: str | None
    recording: str | None = None
    kept_samples: int = 0
    kept_s: float = 0.0
    """simulated time the kept file covers [s]"""
    left: str | None = None
    folder_made_again: bool = False
    """the folder was removed during the capture and made again to hold the file"""


WriterItem = CaptureOpen | CaptureSamples | CaptureParam | CaptureEvent | CaptureClose
"""what the data queue carries"""
WriterControl = CaptureAbort | CaptureRecover | WriterStop
"""what the control queue carries"""
WriterResult = CaptureWritten | CaptureFailed
"""what the results queue carries"""

# --- the diagnosis worker process (service -> worker, worker -> service) ---
# The service starts the worker process with a DiagnosisRequest. The worker's pipe carries any
# number of DiagnosisProgress, then one of DiagnosisDone, DiagnosisRefused or DiagnosisFailed.


@dataclass(frozen=True, slots=True)
class DiagnosisRequest:
    """Diagnose the recording at ``path``; with ``report_dir``, write its report there too."""

    path: str
    report_dir: str | None = None


@dataclass(frozen=True, slots=True)
class DiagnosisProgress:
    """How far the diagnosis is."""

    fraction: float
    """0 ... 1"""
    text: str
    """the step it is at"""


@dataclass(frozen=True, slots=True)
class PlotSeries:
    """What the Diagnose tab draws of a diagnosis's signals, a few thousand samples a curve, each
    None where the diagnosis has no such signals."""

    residual: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    """t [s] and the current residual [A] before and after the found effects (moving samples)"""
    loop: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
    """t [s], the measured velocity and the closed loop re-simulated before and after [rps]"""


@dataclass(frozen=True, slots=True)
class DiagnosisDone:
    """The diagnosis finished."""

    result: dict
    """its JSON (``Diagnosis.to_json()``), with ``report_error`` where the report failed"""
    plot: PlotSeries
    report: str | None = None
    """the report's index, when one was asked for and written"""


@dataclass(frozen=True, slots=True)
class DiagnosisRefused:
    """The recording is not one the diagnosis takes (a DataError's message)."""

    reason: str


@dataclass(frozen=True, slots=True)
class DiagnosisFailed:
    """The diagnosis raised."""

    reason: str
    """the exception's type and message"""


DiagnosisOut = DiagnosisProgress | DiagnosisDone | DiagnosisRefused | DiagnosisFailed
"""what the worker's pipe carries"""
