"""The protective trips' scan of one block, compiled: one pass over the block's samples for
every check (non-finite numbers, overspeed, travel, following error, net time at the current
clamp). At max speed a block holds 10 000 samples, and the dozen numpy calls this replaces
cost the loop about as much as stepping them."""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def scan_block(
    w: np.ndarray,
    u: np.ndarray,
    theta: np.ndarray,
    x: np.ndarray,
    fhat: np.ndarray,
    err: np.ndarray,
    travel_limit_m: float,
    stroke_rev: float,
    follow_rps: float,
    i_max_A: float,
    follow_carry: int,
    sat_carry: int,
) -> tuple:
    """Per block: (all finite, max |omega| [rps], moved outward beyond the soft travel limit,
    touched an end stop, longest run of |error| > follow_rps counting ``follow_carry`` samples
    before the block [samples], that run at the block's end, the largest net count of samples
    at the clamp |u| >= i_max_A (up one at the clamp, down one off it, floored at 0, from
    ``sat_carry``), that count at the block's end)."""
    finite = True
    w_max = 0.0
    outward = False
    end_stop = False
    run, longest = follow_carry, follow_carry
    s, peak = sat_carry, 0
    for k in range(w.size):
        wk, uk, xk, th = w[k], u[k], x[k], theta[k]
        if not (math.isfinite(wk) and math.isfinite(uk) and math.isfinite(th) and math.isfinite(fhat[k])):
            finite = False
        a = abs(wk)
        if a > w_max:
            w_max = a
        if abs(xk) > travel_limit_m and xk * wk > 0:
            outward = True
        if abs(th) >= stroke_rev:
            end_stop = True
        if abs(err[k]) > follow_rps:
            run += 1
            if run > longest:
                longest = run
        else:
            run = 0
        if abs(uk) >= i_max_A:
            s += 1
        elif s > 0:
            s -= 1
        if s > peak:
            peak = s
    return finite, w_max, outward, end_stop, longest, run, peak, s
