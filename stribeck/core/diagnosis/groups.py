"""Effects a recording cannot tell apart (:func:`alike`): a candidate that closes a real part
of the gap on its own but was not found, named beside the found effect whose correction of the
current it follows on this recording. Forward selection keeps one of such a group, the first
that closes most; the others would close the same part of the gap, so they are said, not
dropped (a delay beside a current lag on a probe that does not excite above 100 Hz, a payload
beside a string's stretch or a gear play, which all add to the inertia the loop feels)."""

from __future__ import annotations

import numpy as np

from stribeck.core.diagnosis.data import Recording
from stribeck.core.diagnosis.scoring import Baseline, Ranking

ALIKE_R = 0.9
"""a candidate is alike a found effect when their corrections of u correlate at least this much
over the moving samples ..."""
ALIKE_SHRINK = 0.1
"""... and it closes at least this fraction of the common held-out gap on its own"""


def _correlation(a: np.ndarray, b: np.ndarray) -> float:
    """Pearson's r; 0 where either is constant (a candidate that corrects nothing follows nothing)."""
    if np.ptp(a) == 0.0 or np.ptp(b) == 0.0:
        return 0.0
    return float(np.corrcoef(a, b)[0, 1])


def alike(rec: Recording, base: Baseline, ranking: Ranking, found: list[str]) -> list[dict]:
    """Per found effect, the candidates not found that it cannot be told from on this recording,
    each with the correlation ``r`` of the two corrections and its own ``heldout_shrink`` (both
    fitted alone against the re-identified model); found effects without any are left out."""
    shrinks = {f.name: shrink for f, _, shrink in ranking.scored}
    corrections = {f.name: (f.u_hat - base.u_nominal)[rec.moving] for f, _, _ in ranking.scored}
    groups: dict[str, list[dict]] = {n: [] for n in found if n in shrinks}
    for name, shrink in shrinks.items():
        if name in found or not shrink >= ALIKE_SHRINK:
            continue
        rs = {g: _correlation(corrections[name], corrections[g]) for g in groups}
        best = max(rs, key=lambda g: rs[g], default=None)
        if best is not None and rs[best] >= ALIKE_R:
            groups[best].append({"name": name, "r": rs[best], "heldout_shrink": shrink})
    return [
        {"found": g, "alike": sorted(members, key=lambda m: -m["r"]), "reason": _reason(g, members)}
        for g, members in groups.items()
        if members
    ]


def _reason(found: str, members: list[dict]) -> str:
    named = ", ".join(f"{m['name']} (r = {m['r']:.2f}, alone {m['heldout_shrink']:.0%})" for m in members)
    return (
        f"{found} cannot be told from {named} on this recording: their corrections of the current "
        "follow each other, so beside it they close nothing more, and a recording that excites them "
        "apart decides"
    )


def alike_text(groups: list[dict]) -> str:
    """The verdict's clause for ``groups`` ("" without any)."""
    if not groups:
        return ""
    parts = [f"{g['found']} from {' or '.join(m['name'] for m in g['alike'])}" for g in groups]
    return "; not told apart on this recording: " + ", ".join(parts)
