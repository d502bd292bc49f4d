"""The loop's state snapshot as a typed model: what ``GET /api/state`` answers (its response
model, so the OpenAPI document describes every field), what the panel reads by attribute, and
what a websocket frame carries (``FRAME_FIELDS``, a declared subset).

The loop thread builds one up to 100 times a second: a frozen dataclass, cheap to build and to pickle
across the process boundary; nested documents stay plain JSON (their shapes are TypedDicts)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from pydantic import ConfigDict
from typing_extensions import TypedDict  # pydantic needs it on Python < 3.12

DOCSTRINGS = ConfigDict(use_attribute_docstrings=True)


class Trip(TypedDict):
    """Why the loop stopped itself; cleared by an acknowledge."""

    reason: str
    """what tripped (a limit's name)"""
    detail: str | None
    """the value against its limit, in units"""
    at_s: float
    """the loop's simulated time of the trip [s]"""


class Identification(TypedDict, total=False):
    """Where the identification stands."""

    progress: float
    """done, 0 to 1 [-]"""
    pairs: int
    """velocity-current pairs measured, once done"""


class Training(TypedDict, total=False):
    """The training job; the weights once done."""

    state: str
    """running, done, failed or cancelled"""
    epoch: int
    sse: float | None
    """sum of squared errors at this epoch [A^2]"""
    epochs: int
    final_sse: float
    stop_reason: str
    error: str
    W1: list
    W2: list


class WsClient(TypedDict):
    """A websocket client watching now."""

    id: int
    rate_hz: float
    frames_sent: int
    frames_dropped: int


for _td in (Trip, Identification, Training, WsClient):
    _td.__pydantic_config__ = DOCSTRINGS  # type: ignore[attr-defined]


@dataclass(frozen=True, slots=True)
class LoopState:
    """One snapshot of the loop, its settings and its jobs."""

    __pydantic_config__ = DOCSTRINGS

    mode: str
    """idle, identify, track, open_loop, ..."""
    activity: str | None
    """a procedure running inside the mode (homing, presliding), else None"""
    sim_time_s: float
    """the loop's simulated time [s]"""
    controller: str
    """the controller in use (the tracking one while tracking)"""
    speed: str
    """the pace asked for: a factor of real time ("1", "10") or "max\""""
    realtime_factor: float
    """simulated seconds per wall second, measured [-]"""
    steps_per_s: float
    """loop steps per wall second, measured [1/s]"""
    lateness_p50_ms: float
    """median lateness of a block against its deadline over the window [ms]"""
    lateness_p99_ms: float
    """99th percentile of the lateness over the window [ms]"""
    lateness_max_ms: float
    """worst lateness over the window [ms]"""
    lateness_window_blocks: int
    """blocks in the lateness window"""
    blocks: int
    """blocks stepped since the loop started"""
    loop_cpu_s: float
    """CPU time of the loop thread [s]"""
    commands_applied: int
    """commands the loop applied since it started"""
    signals: dict[str, float]
    """each signal's last sample, in its unit (omega [rps], x [m], i [A], ...)"""
    cycle_rms_rps: float | None
    """RMS velocity error of the last finished reference cycle [rps]"""
    mean_cycle_rms_rps: float | None
    """mean of the cycle RMS since the tracking started [rps]"""
    cycles: int
    """finished reference cycles since the tracking started"""
    cycle_rms_history_rps: list[float]
    """the last cycles' RMS velocity errors [rps]"""
    trip: Trip | None
    """the trip that stopped the loop, until acknowledged"""
    error: str | None
    """the last error the loop reported"""
    identification: Identification | None
    """the identification's progress [0-1] and its pairs"""
    training: Training
    """the training job: state, epoch, SSE [A^2], the trained weights once done"""
    params: dict[str, Any]
    """every live parameter, as ``GET /api/params`` answers"""
    adaptation: dict[str, Any] | None
    """nfl_adaptive's adapted W2 [A] and its update count, while it runs"""
    informed: dict[str, Any] | None
    """nfl_informed's compensation from the diagnosis, once set"""
    presliding: dict[str, Any] | None
    """the last presliding test's result"""
    captures: list[dict[str, Any]]
    """the captures the engine keeps, newest last"""
    writer_restarts: int
    """times the capture writer process was restarted"""
    writer_pid: int | None
    """the capture writer process's pid"""
    events: list[dict[str, Any]]
    """the last 20 loop events (trips, late blocks, modes, ...)"""
    loop_scheduling: str
    """the loop's scheduling class (normal, or the real-time class it got)"""
    loop_warm: bool
    """whether the compiled kernels are loaded"""
    loop_process: dict[str, Any] | None = None
    """the loop process's pid and its helper threads, when the loop runs in a process of its own"""
    blocks_not_shown: int | None = None
    """blocks the loop process dropped for display (the server read too slowly), in that case"""
    clients: list[WsClient] = field(default_factory=list)
    """the websocket clients watching now (the server adds them: the loop knows none)"""

    def to_json(self) -> dict[str, Any]:
        """The snapshot as a JSON object (shallow: the members are JSON already)."""
        return {f: getattr(self, f) for f in FIELDS}

    def replace(self, **changes) -> LoopState:
        return dataclasses.replace(self, **changes)


FIELDS = tuple(f.name for f in dataclasses.fields(LoopState))


FRAME_LEAVES_OUT = ("cycle_rms_history_rps",)
"""what a frame's state leaves out: it changes once a cycle, and ``GET /api/state`` has it"""

FRAME_FIELDS = tuple(f for f in FIELDS if f not in FRAME_LEAVES_OUT)
"""the fields a websocket frame's state carries, a declared subset of LoopState's"""
