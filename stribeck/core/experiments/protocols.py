"""The standard recordings of ``shared/RIG.md``: each protocol fixes its reference and its
controller, so that a recording that names its protocol can be re-simulated in closed loop.

* ``tracking``: 20 cycles of 12 sin 2.5t under the PID with the simulation gains;
* ``identify``: the identification sweep under the PI controller;
* ``gap-probe``: NFL (paper weights, simulation gains) through tracking, a sweep across the
  stroke and a chirp on a drift, about 59 s.
* ``gap-probe-slow`` (the project's, not RIG.md's): the gap probe, then slow holds of +-0.3,
  +-0.2 and +-0.1 rps under the identification's PI, about 72 s: below the gap probe's slowest
  hold (0.5 rps) lies most of the Stribeck curve, so F_S and omega_s are identified there. The
  NFL cannot hold them (at rest its sign neuron reads zero and J' K_V e stays below F_S); the
  PI's integral breaks away and holds them without stick-slip.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, replace

import numpy as np

from stribeck.core.experiments.identify import identify_procedure, run_blocks
from stribeck.core.loop import ClosedLoop, LoopConfig
from stribeck.core.names import PROTOCOLS
from stribeck.core.network.model import PAPER_WEIGHTS
from stribeck.core.params import GAIN_SETS, IDENTIFY_PI_GAINS, NOMINAL_RIG, TRACK_CYCLES
from stribeck.core.reference import PAPER_REFERENCE, Table
from stribeck.core.trace import Trace


def smooth_steps(
    t: np.ndarray, steps: list[tuple[float, float]], smooth_s: float, start: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """A staircase from ``start`` through ``steps`` ((level [rps], time [s]) each), every step a
    raised cosine over ``smooth_s`` [s]: (omega [rps], d omega/dt [rps/s]) at ``t`` [s]."""
    w, dw, prev = np.full(t.shape, float(start)), np.zeros(t.shape), start
    for v, t_j in steps:
        s = np.clip((t - t_j) / smooth_s, 0.0, 1.0)
        w = w + (v - prev) * 0.5 * (1.0 - np.cos(math.pi * s))
        inside = (t > t_j) & (t < t_j + smooth_s)
        dw = dw + inside * (v - prev) * 0.5 * math.pi / smooth_s * np.sin(math.pi * s)
        prev = v
    return w, dw


@dataclass(frozen=True)
class GapProbe:
    """The gap probe's schedule (``shared/RIG.md``)."""

    track_cycles: int = 10
    sweep: tuple[tuple[float, float], ...] = ((2.0, 10.0), (-2.0, 10.0), (0.5, 2.0), (-0.5, 2.0))
    """(velocity [rps], duration [s]) holds across the stroke"""
    smooth_s: float = 0.2
    """steps between holds are smoothed over this [s]"""
    chirp_s: float = 10.0
    chirp_amplitude_rps: float = 1.5
    chirp_f0_Hz: float = 1.0
    chirp_f1_Hz: float = 50.0
    drift_rps: float = 3.0

    @property
    def track_s(self) -> float:
        return self.track_cycles * PAPER_REFERENCE.period_s

    @property
    def sweep_s(self) -> float:
        return sum(d for _, d in self.sweep)

    @property
    def duration_s(self) -> float:
        return self.track_s + self.sweep_s + self.chirp_s

    def phases(self) -> list[tuple[str, float, float]]:
        """(name, start [s], end [s]) of the three parts."""
        a, b = self.track_s, self.track_s + self.sweep_s
        return [("tracking", 0.0, a), ("sweep", a, b), ("chirp", b, self.duration_s)]

    def velocity(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(omega_d [rps], d omega_d/dt [rps/s]) at the times ``t_s`` [s]."""
        t = np.asarray(t_s, dtype=float)
        amp, f = PAPER_REFERENCE.amplitude_rps, PAPER_REFERENCE.frequency_rad_s
        w = np.where(t < self.track_s, amp * np.sin(f * t), 0.0)
        dw = np.where(t < self.track_s, amp * f * np.cos(f * t), 0.0)
        # holds and the chirp's drift: a staircase of levels, each step a raised cosine
        t_chirp = self.track_s + self.sweep_s
        levels, starts, t0 = [], [], self.track_s
        for v, d in self.sweep:
            levels.append(v)
            starts.append(t0)
            t0 += d
        levels += [self.drift_rps, -self.drift_rps]
        starts += [t_chirp, t_chirp + 0.5 * self.chirp_s]
        sw, sdw = smooth_steps(t, list(zip(levels, starts, strict=True)), self.smooth_s)
        w, dw = w + sw, dw + sdw
        # the chirp: frequency rising logarithmically from f0 to f1
        tau = t - t_chirp
        on = (tau >= 0.0) & (tau <= self.chirp_s)
        r = math.log(self.chirp_f1_Hz / self.chirp_f0_Hz) / self.chirp_s
        tc = np.clip(tau, 0.0, self.chirp_s)
        phase = 2.0 * math.pi * self.chirp_f0_Hz * (np.exp(r * tc) - 1.0) / r
        freq = 2.0 * math.pi * self.chirp_f0_Hz * np.exp(r * tc)
        w = w + on * self.chirp_amplitude_rps * np.sin(phase)
        dw = dw + on * self.chirp_amplitude_rps * freq * np.cos(phase)
        return w, dw

    def reference(self, dt_s: float = NOMINAL_RIG.dt_s) -> Table:
        n = round(self.duration_s / dt_s)
        t = np.arange(n) * dt_s
        w, dw = self.velocity(t)
        th = np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * dt_s)])  # trapezoid [rev]
        return Table(np.vstack([w, dw, th]), dt_s, name="gap-probe")


GAP_PROBE = GapProbe()


@dataclass(frozen=True)
class SlowHolds:
    """``gap-probe-slow``'s second part: holds at +v, -v for each of ``levels_rps``, under the
    identification's PI, starting from the gap probe's last velocity."""

    levels_rps: tuple[float, ...] = (0.3, 0.2, 0.1)
    hold_s: float = 2.0
    """each hold's length, its step included [s]"""
    smooth_s: float = 0.2
    """steps between holds are smoothed over this [s], as the gap probe's"""

    @property
    def duration_s(self) -> float:
        return 2 * len(self.levels_rps) * self.hold_s

    def holds(self) -> list[tuple[float, float]]:
        """(velocity [rps], start [s]) of each hold, from the part's start."""
        vs = [s * v for v in self.levels_rps for s in (1.0, -1.0)]
        return [(v, j * self.hold_s) for j, v in enumerate(vs)]

    def reference(self, start_rps: float, dt_s: float = NOMINAL_RIG.dt_s) -> Table:
        n = round(self.duration_s / dt_s)
        t = np.arange(n) * dt_s
        w, dw = smooth_steps(t, self.holds(), self.smooth_s, start_rps)
        th = np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * dt_s)])
        return Table(np.vstack([w, dw, th]), dt_s, name="slow-holds")


SLOW_HOLDS = SlowHolds()


def protocol_phases(protocol: str) -> list[tuple[str, float, float]] | None:
    """(name, start [s], end [s]) of a gap probe's parts; None for the other protocols."""
    if protocol == "gap-probe":
        return GAP_PROBE.phases()
    if protocol == "gap-probe-slow":
        end = GAP_PROBE.duration_s
        return [*GAP_PROBE.phases(), ("slow holds", end, end + SLOW_HOLDS.duration_s)]
    return None


def protocol_loop(protocol: str, standin=None) -> ClosedLoop:
    """The closed loop a protocol runs under (its controller and gains), on ``standin`` or
    the nominal rig."""
    if protocol == "tracking":
        cfg = LoopConfig(controller="pid", gains=GAIN_SETS["sim"]["pid"], reference=PAPER_REFERENCE, standin=standin)
    elif protocol in ("gap-probe", "gap-probe-slow"):
        cfg = LoopConfig(
            controller="nfl",
            gains=GAIN_SETS["sim"]["nfl"],
            weights=PAPER_WEIGHTS,
            reference=GAP_PROBE.reference(),
            standin=standin,
        )
    elif protocol == "identify":
        cfg = LoopConfig(controller="pi", gains=IDENTIFY_PI_GAINS, standin=standin)
    else:
        raise ValueError(f"unknown protocol {protocol!r}; choose one of {', '.join(PROTOCOLS)}")
    return ClosedLoop(cfg)


def protocol_steps(protocol: str, dt_s: float = NOMINAL_RIG.dt_s) -> int | None:
    """Steps of a protocol with a fixed length (None for identify, which ends by itself)."""
    if protocol == "tracking":
        return math.ceil(TRACK_CYCLES * PAPER_REFERENCE.period_s / dt_s)
    if protocol == "gap-probe":
        return round(GAP_PROBE.duration_s / dt_s)
    if protocol == "gap-probe-slow":
        return round(GAP_PROBE.duration_s / dt_s) + round(SLOW_HOLDS.duration_s / dt_s)
    return None


def run_protocol(protocol: str, standin=None, block_steps: int = 20_000) -> Iterator[Trace]:
    """The protocol's blocks at the loop's 10 kHz, from rest at x = 0."""
    loop = protocol_loop(protocol, standin)
    dt = loop.config.rig.dt_s
    if protocol == "identify":
        yield from identify_procedure(loop, block_steps=block_steps)
        return
    if protocol == "gap-probe-slow":
        yield from run_blocks(loop, round(GAP_PROBE.duration_s / dt), block_steps)
        end_rps = float(GAP_PROBE.velocity(np.array([GAP_PROBE.duration_s]))[0][0])
        slow = SLOW_HOLDS.reference(end_rps, dt)
        loop.configure(replace(loop.config, controller="pi", gains=IDENTIFY_PI_GAINS, reference=slow))
        loop.restart_reference()
        yield from run_blocks(loop, round(SLOW_HOLDS.duration_s / dt), block_steps)
        return
    yield from run_blocks(loop, protocol_steps(protocol, dt), block_steps)
