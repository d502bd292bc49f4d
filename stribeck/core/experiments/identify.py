"""Identification: constant-velocity holds under the PI controller (68 speeds x 2
directions = 136 velocity-current pairs), then stiction points from slow current ramps.

The sweep is a generator of blocks (:func:`identify_procedure`) so that a driver can pace it,
record it and show it between two blocks (the server does); :func:`identify` runs it headless.
"""

from __future__ import annotations

from collections.abc import Generator
from dataclasses import dataclass, replace

import numpy as np

from stribeck.core.experiments.home import home_procedure
from stribeck.core.loop import ClosedLoop, LoopConfig
from stribeck.core.network.lm import TrainingData
from stribeck.core.params import IDENTIFY_PI_GAINS, IDENTIFY_PLAN, NOMINAL_FRICTION, NOMINAL_RIG, IdentifyPlan
from stribeck.core.reference import Constant
from stribeck.core.trace import Trace


@dataclass(frozen=True)
class IdentificationResult:
    omega_rps: np.ndarray
    """mean measured velocity of each settled hold [rps] (136)"""
    current_A: np.ndarray
    """mean current of each settled hold [A] (136)"""
    omega_ref_rps: np.ndarray
    """commanded velocity of each hold [rps]"""
    stiction_omega_rps: np.ndarray
    """+band, -band [rps], where the paper puts its stiction points"""
    stiction_current_A: np.ndarray
    """breakaway current of the ramp in each direction [A]"""
    max_abs_x_m: float
    """largest carriage excursion during the whole run [m]"""
    duration_s: float
    """simulated duration [s]"""

    @property
    def pairs(self) -> int:
        return int(self.omega_rps.size)

    def training_data(self) -> TrainingData:
        """The 136 pairs plus the two stiction points, as the paper trains on them."""
        return TrainingData(
            np.concatenate([self.omega_rps, self.stiction_omega_rps]),
            np.concatenate([self.current_A, self.stiction_current_A]),
        )

    def to_json(self) -> dict:
        return {
            "pairs": self.pairs,
            "omega_rps": self.omega_rps.tolist(),
            "current_A": self.current_A.tolist(),
            "omega_ref_rps": self.omega_ref_rps.tolist(),
            "stiction_omega_rps": self.stiction_omega_rps.tolist(),
            "stiction_current_A": self.stiction_current_A.tolist(),
            "max_abs_x_m": self.max_abs_x_m,
            "duration_s": self.duration_s,
        }


def speeds(plan: IdentifyPlan = IDENTIFY_PLAN) -> np.ndarray:
    """The hold speeds [rps], log-spaced: denser at low speed."""
    return np.geomspace(plan.speed_min_rps, plan.speed_max_rps, plan.n_speeds)


def hold_steps(speed_rps: float, plan: IdentifyPlan, dt_s: float) -> int:
    """Length of one hold [steps]: at most ``hold_max_s``, and short enough at high speed that
    one hold travels at most ``hold_travel_rev``."""
    return round(min(plan.hold_max_s, plan.hold_travel_rev / speed_rps) / dt_s)


def planned_duration_s(plan: IdentifyPlan = IDENTIFY_PLAN, dt_s: float = NOMINAL_RIG.dt_s) -> float:
    """Expected simulated length of the identification [s] (the ramps' length is estimated
    from the nominal static level), for a progress display."""
    holds = sum(2 * hold_steps(s, plan, dt_s) for s in speeds(plan)) * dt_s
    ramps = 2 * min(plan.ramp_max_s, NOMINAL_FRICTION.F_S_A / plan.ramp_rate_A_per_s)
    return holds + 4 * plan.rest_s + ramps


def _collect(gen: Generator[Trace, None, object]) -> Generator[Trace, None, list[Trace]]:
    out = []
    for tr in gen:
        out.append(tr)
        yield tr
    return out


def run_blocks(loop: ClosedLoop, n: int, block: int, u_A: float = 0.0) -> Generator[Trace, None, list[Trace]]:
    """``n`` steps of ``loop`` as configured (``u_A`` [A]: its open-loop current reference),
    ``block`` at a time; yields each block's trace and returns them all."""
    out = []
    while n > 0:
        tr = loop.run(min(block, n), u_A)
        out.append(tr)
        n -= len(tr)
        yield tr
    return out


def identify_procedure(
    loop: ClosedLoop | None = None,
    plan: IdentifyPlan = IDENTIFY_PLAN,
    block_steps: int = 10_000,
) -> Generator[Trace, None, IdentificationResult]:
    """Run the identification on ``loop`` (a fresh nominal one by default), yielding each
    block's trace; returns the :class:`IdentificationResult`."""
    if loop is None:
        loop = ClosedLoop(
            LoopConfig(controller="pi", gains=IDENTIFY_PI_GAINS, rig=NOMINAL_RIG, friction=NOMINAL_FRICTION)
        )
    t_start = loop.t_s
    max_x = 0.0
    # start from the middle of the stroke: the sweep is planned around x = 0
    for tr in (yield from _collect(home_procedure(loop, block_steps=50))):
        max_x = max(max_x, float(np.abs(tr["x"]).max()))
    base = replace(loop.config, controller="pi", gains=IDENTIFY_PI_GAINS)
    loop.configure(base, reset_controller=True)
    dt = base.rig.dt_s
    w_ref, w_meas, i_meas = [], [], []
    for speed in speeds(plan):
        # alternate the order, starting towards the middle of the stroke, so the pair nets out
        first = -1.0 if loop.x[0] > 0 else 1.0
        for direction in (first, -first):
            v = float(direction * speed)
            loop.configure(replace(base, reference=Constant(v)))
            n = hold_steps(speed, plan, dt)
            traces = yield from run_blocks(loop, n, block_steps)
            tr = Trace.concat(traces)
            settled = slice(int(plan.settle_fraction * n), n)
            w_ref.append(v)
            w_meas.append(float(np.mean(tr["omega"][settled])))
            i_meas.append(float(np.mean(tr["u"][settled])))
            max_x = max(max_x, float(np.abs(tr["x"]).max()))
    # stiction: rest, then a slow open-loop ramp until the carriage breaks away, each way
    band = base.rig.karnopp_band_rps
    ramp_block = max(1, round(1e-3 / dt))
    breakaway = []
    for direction in (1.0, -1.0):
        loop.configure(replace(base, controller="open_loop", gains=None), reset_controller=True)
        for tr in (yield from run_blocks(loop, round(plan.rest_s / dt), block_steps)):
            max_x = max(max_x, float(np.abs(tr["x"]).max()))
        u0, found = 0.0, None
        for _ in range(round(plan.ramp_max_s / dt / ramp_block)):
            u = u0 + direction * plan.ramp_rate_A_per_s * dt * np.arange(ramp_block)
            tr = loop.run(ramp_block, u)
            yield tr
            u0 = float(u[-1] + direction * plan.ramp_rate_A_per_s * dt)
            moving = np.flatnonzero(np.abs(np.append(tr["omega"][1:], loop.x[1])) > plan.motion_threshold_rps)
            if moving.size:
                found = abs(float(tr["u"][moving[0]]))  # the command that broke it loose
                break
        breakaway.append(direction * (found if found is not None else np.nan))
        for tr in (yield from run_blocks(loop, round(plan.rest_s / dt), block_steps)):
            max_x = max(max_x, float(np.abs(tr["x"]).max()))
    return IdentificationResult(
        omega_rps=np.array(w_meas),
        current_A=np.array(i_meas),
        omega_ref_rps=np.array(w_ref),
        stiction_omega_rps=np.array([band, -band]),
        stiction_current_A=np.array(breakaway),
        max_abs_x_m=max_x,
        duration_s=loop.t_s - t_start,
    )


def finish(gen: Generator):
    """Run a procedure (a generator of block traces) to its end headless: what it returns."""
    try:
        while True:
            next(gen)
    except StopIteration as stop:
        return stop.value


def identify(loop: ClosedLoop | None = None, plan: IdentifyPlan = IDENTIFY_PLAN) -> IdentificationResult:
    """Run the whole identification headless."""
    return finish(identify_procedure(loop, plan, block_steps=50_000))
