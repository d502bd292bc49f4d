"""Homing: drive the carriage slowly back to x = 0 (a P position loop around the PI
velocity loop), as a generator of blocks like the identification."""

from __future__ import annotations

from collections.abc import Generator
from dataclasses import replace

import numpy as np

from stribeck.core.loop import ClosedLoop
from stribeck.core.params import HOME, IDENTIFY_PI_GAINS, HomeParams
from stribeck.core.reference import Constant
from stribeck.core.trace import Trace


def home_procedure(
    loop: ClosedLoop, block_steps: int = 50, params: HomeParams = HOME, timeout_s: float = 60.0
) -> Generator[Trace, None, bool]:
    """Yields each block; returns True once |theta| < done_rev and the carriage is slow, False
    on timeout. Leaves the loop in open loop with zero current either way."""
    base = replace(loop.config, controller="pi", gains=IDENTIFY_PI_GAINS)
    t_end = loop.t_s + timeout_s
    homed = False
    first = True
    while loop.t_s < t_end:
        theta, omega = float(loop.x[0]), float(loop.x[1])
        if abs(theta) < params.done_rev and abs(omega) < 0.05:
            homed = True
            break
        w = float(np.clip(-params.gain_per_s * theta, -params.speed_rps, params.speed_rps))
        loop.configure(replace(base, reference=Constant(w)), reset_controller=first)
        first = False
        yield loop.run(block_steps)
    loop.configure(replace(base, controller="open_loop", gains=None), reset_controller=True)
    return homed
