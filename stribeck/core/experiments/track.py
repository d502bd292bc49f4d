"""Tracking: the chosen controller follows 12 sin(2.5 t) [rps]; RMS velocity error per
trajectory cycle, averaged over 20 cycles (the paper's criterion)."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, replace

import numpy as np

from stribeck.core.experiments.cycles import EDGE, CycleRms
from stribeck.core.loop import ClosedLoop, LoopConfig
from stribeck.core.network.model import PAPER_WEIGHTS
from stribeck.core.params import GAIN_SETS, NOMINAL_FRICTION, NOMINAL_RIG, TRACK_CYCLES, NetworkWeights
from stribeck.core.reference import PAPER_REFERENCE, Sine
from stribeck.core.trace import Trace


@dataclass(frozen=True)
class TrackResult:
    cycle_rms_rps: np.ndarray
    """RMS of omega_ref - omega over each cycle [rps]"""
    trace: Trace

    @property
    def mean_rms_rps(self) -> float:
        """mean of the cycle RMS values [rps]"""
        return float(np.mean(self.cycle_rms_rps))


def cycle_rms(trace: Trace, period_s: float, cycles: int | None = None) -> np.ndarray:
    """RMS velocity error [rps] of each cycle [k*T, (k+1)*T) of a run that starts at t = 0
    (``cycles`` of them, or every one it completes)."""
    rms = cycle_rms_from(trace["t"], trace["error"], period_s, 0.0)
    return rms[:cycles] if cycles is not None else rms


def cycle_rms_from(t_s: np.ndarray, error_rps: np.ndarray, period_s: float, t0_s: float) -> np.ndarray:
    """RMS of ``error_rps`` [rps] over each full cycle [t0 + k*T, t0 + (k+1)*T) that the
    samples at ``t_s`` [s] cover from start to end (a recording of part of a run)."""
    keep = t_s >= t0_s - EDGE * period_s
    t, e = t_s[keep] - t0_s, error_rps[keep]
    if t.size < 2:
        return np.zeros(0)
    acc = CycleRms(period_s)
    acc.add(t, e)
    acc.close_if_complete(float(t[-1]), float(np.median(np.diff(t))))
    return np.asarray(acc.values)


def track(
    controller: str = "nfl",
    gains=None,
    weights: NetworkWeights = PAPER_WEIGHTS,
    *,
    gain_set: str = "sim",
    cycles: int = TRACK_CYCLES,
    reference: Sine = PAPER_REFERENCE,
    rig=NOMINAL_RIG,
    friction=NOMINAL_FRICTION,
    standin=None,
    changes: tuple = (),
    J_hat_A_per_rps2: float | None = None,
    cogging_ff: tuple = (0.0, 0.0, 0.0),
) -> TrackResult:
    """Run ``cycles`` periods of ``reference`` from rest at theta = 0 and score them.
    ``gains`` default to the ``gain_set`` (sim or exp) of ``controller``; ``standin`` (a
    :class:`stribeck.core.standin.Standin`) replaces the nominal plant. ``changes``: (cycle, stand-in)
    pairs, the plant swapped under the running controller at the start of that cycle (the
    payload step). ``J_hat_A_per_rps2``: the controller's inertia estimate [A per rps/s] (None:
    the datasheet's); ``cogging_ff``: (amplitude [A], per rev, phase [rad]) of a ripple added to
    F_hat at the measured angle (:class:`stribeck.core.loop.LoopConfig`)."""
    gains = GAIN_SETS[gain_set][controller] if gains is None else gains
    loop = ClosedLoop(
        LoopConfig(
            controller=controller,
            gains=gains,
            weights=weights,
            reference=reference,
            rig=rig,
            friction=friction,
            standin=standin,
            J_hat_A_per_rps2=J_hat_A_per_rps2,
            cogging_ff=cogging_ff,
        )
    )
    n = math.ceil(cycles * reference.period_s / rig.dt_s)
    cuts = sorted({min(n, max(0, round(c * reference.period_s / rig.dt_s))) for c, _ in changes} | {0, n})
    plants = dict((min(n, max(0, round(c * reference.period_s / rig.dt_s))), sd) for c, sd in changes)
    parts = []
    for a, b in itertools.pairwise(cuts):
        if a in plants:
            loop.configure(replace(loop.config, standin=plants[a]))
        parts.append(loop.run(b - a))
    tr = parts[0] if len(parts) == 1 else Trace.concat(parts, parts[0].meta)
    return TrackResult(cycle_rms(tr, reference.period_s, cycles), tr)
