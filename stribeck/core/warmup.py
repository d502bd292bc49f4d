"""The compiled kernels a live loop may call, compiled (or loaded from numba's cache) with the
signatures it calls them with, before it needs them: numba compiles a signature at its first
call, and on a fresh install that stalled a running loop for over a second (the presliding
test, the identification's ramp).

Each kernel is called here the way :class:`stribeck.core.loop.ClosedLoop` calls it, on a loop of its
own, so the argument types are the live loop's by construction."""

from __future__ import annotations

import numpy as np

from stribeck.core.loop import ClosedLoop, LoopConfig, run_block
from stribeck.core.reference import PAPER_REFERENCE, Constant, _sample
from stribeck.core.standin import Standin
from stribeck.core.standin import kernel as K


def live_kernels() -> list:
    """The numba dispatchers a live loop calls from Python: the nominal and the stand-in's block
    step, and the reference's sampler (nfl_informed tabulates its reference with it)."""
    return [run_block, K.standin_block, _sample]


def warm_up() -> None:
    """Call every kernel of :func:`live_kernels` once, on a few steps of loops of their own."""
    nominal = ClosedLoop(LoopConfig(controller="open_loop", reference=Constant(0.0)))
    nominal.run(2)  # a constant current (the live loop's blocks)
    nominal.run(2, np.zeros(2))  # a current per step (presliding, the identification's ramp)
    standin = ClosedLoop(LoopConfig(controller="open_loop", standin=Standin.unit((), spread=None, noise=False)))
    standin.run(2)
    standin.run(2, np.zeros(2))
    PAPER_REFERENCE.sample(np.zeros(2))
