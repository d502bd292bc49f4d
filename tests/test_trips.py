"""The compiled trip scan against the plain numpy definitions it replaced."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from stribeck.core.trips import scan_block


def run_length(flags, carry):
    if flags.all():
        return carry + flags.size, carry + flags.size
    idx = np.flatnonzero(~flags)
    runs = np.diff(np.concatenate([[-1], idx, [flags.size]])) - 1
    return max(carry + int(idx[0]), int(runs.max())), int(flags.size - idx[-1] - 1)


def net_time(flags, carry):
    c = np.cumsum(np.where(flags, 1, -1))
    s = np.maximum(carry + c, c - np.minimum(np.minimum.accumulate(c), 0))
    return int(s.max()), int(s[-1])


@settings(max_examples=300, deadline=None)
@given(
    n=st.integers(1, 60),
    seed=st.integers(0, 2**32 - 1),
    follow_carry=st.integers(0, 50),
    sat_carry=st.integers(0, 50),
)
def test_scan_matches_the_numpy_definitions(n, seed, follow_carry, sat_carry):
    rng = np.random.default_rng(seed)
    w, u, theta, x, fhat, err = (rng.normal(0, s, n) for s in (10, 0.5, 3, 0.2, 0.1, 1))
    if rng.random() < 0.2:
        w[rng.integers(n)] = np.nan
    finite, w_max, outward, end_stop, longest, run, peak, s = scan_block(
        w, u, theta, x, fhat, err, 0.25, 4.0, 1.0, 0.6, follow_carry, sat_carry
    )
    assert finite == bool(np.isfinite(w).all())
    if finite:
        assert w_max == np.abs(w).max()
    assert outward == bool(((np.abs(x) > 0.25) & (x * w > 0)).any())
    assert end_stop == bool((np.abs(theta) >= 4.0).any())
    assert (longest, run) == run_length(np.abs(err) > 1.0, follow_carry)
    assert (peak, s) == net_time(np.abs(u) >= 0.6, sat_carry)
