"""Many nominal rigs in one compiled call: ``prange`` over rigs, each stepping the same
:func:`stribeck.core.loop.run_block` as the single-rig loop in chunks, keeping only the sum of the
squared velocity error [rps^2] (no trace: 20 cycles are 0.5 M samples a rig). Only the
controller gains differ from rig to rig. For ``stribeck bench-sweep``'s batched figure."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from numba import njit, prange

from stribeck.core.control import KIND
from stribeck.core.loop import LoopConfig, run_block
from stribeck.core.network.model import PAPER_WEIGHTS
from stribeck.core.params import GAIN_SETS, NOMINAL_FRICTION, NOMINAL_RIG
from stribeck.core.reference import PAPER_REFERENCE, kernel_table
from stribeck.core.rig import plant_vector
from stribeck.core.trips import N_GUARD

CHUNK_STEPS = 10_000
"""steps per run_block call inside a rig: 1 s simulated, 560 kB of samples (in cache)"""


@njit(cache=True, nogil=True)
def _one(n_steps, plant, fp, ckind, cp, W1, W2, rkind, rp, rtab):
    """Sum of the squared velocity error [rps^2] of one rig over ``n_steps`` from rest."""
    x = np.zeros(3)
    cs = np.zeros(2)
    rs = np.zeros(3)
    u_ref = np.zeros(CHUNK_STEPS)
    out = np.empty((7, CHUNK_STEPS))
    guard = np.zeros(N_GUARD)  # off: a sweep scores its points, the trips are scanned after
    acc = 0.0
    k = 0
    while k < n_steps:
        m = min(CHUNK_STEPS, n_steps - k)
        if m < CHUNK_STEPS:
            u_ref = np.zeros(m)
            out = np.empty((7, m))
        run_block(k, x, cs, plant, fp, ckind, cp, W1, W2, rkind, rp, rtab, rs, 0, 0.0, u_ref, out, guard)
        for j in range(m):
            e = out[5, j] - out[1, j]
            acc += e * e
        k += m
    return acc


@njit(parallel=True, cache=True)
def _many(n_steps, plant, fp, ckind, CP, W1, W2, rkind, rp, rtab, sq):
    for r in prange(CP.shape[0]):
        sq[r] = _one(n_steps, plant, fp, ckind, CP[r].copy(), W1, W2, rkind, rp, rtab)


def nfl_configs(kv_per_s: np.ndarray) -> list[LoopConfig]:
    base = GAIN_SETS["sim"]["nfl"]
    return [LoopConfig(controller="nfl", gains=replace(base, kv=float(kv))) for kv in kv_per_s]


def track_many_rms(kv_per_s: np.ndarray, cycles: int = 20) -> np.ndarray:
    """RMS velocity error over the whole run [rps] of one NFL rig per ``kv`` [1/s]."""
    cfgs = nfl_configs(kv_per_s)
    CP = np.stack([c.controller_vector() for c in cfgs])
    n = math.ceil(cycles * PAPER_REFERENCE.period_s / NOMINAL_RIG.dt_s)
    rkind, rp = PAPER_REFERENCE.kernel_params()
    W1 = np.ascontiguousarray(PAPER_WEIGHTS.W1 * PAPER_WEIGHTS.mask)
    W2 = np.ascontiguousarray(PAPER_WEIGHTS.W2, dtype=float)
    sq = np.zeros(len(cfgs))
    _many(n, plant_vector(NOMINAL_RIG), NOMINAL_FRICTION.kernel_params(), KIND["nfl"], CP, W1, W2, rkind, rp,
          kernel_table(PAPER_REFERENCE), sq)  # fmt: skip
    return np.sqrt(sq / n)


def track_one_rms(kv: float, cycles: int = 20) -> float:
    """The same figure from the single-rig loop (:class:`stribeck.core.loop.ClosedLoop`, a trace)."""
    from stribeck.core.loop import ClosedLoop

    n = math.ceil(cycles * PAPER_REFERENCE.period_s / NOMINAL_RIG.dt_s)
    tr = ClosedLoop(nfl_configs(np.array([kv]))[0]).run(n)
    return float(np.sqrt(np.mean(tr["error"] ** 2)))
