"""The verdict: which known effects explain the gap, or that none does and what the remainder
is.

* ``explained_share`` = 1 - gap after the found effects / gap of the re-identified model, on
  the common held-out metric.
* ``outside_catalogue`` when (a) the gap left after the found effects is more than
  REMAINING_SHARE of the re-identified model's gap and more than FLOOR_FACTOR times the null
  floor (the gap a null recording of the same protocol leaves), or (b) the refit is
  implausible.
* Plausibility of the refit: each nominal parameter's tolerance is the unit spread
  (UNIT_TOLERANCE of the datasheet's value) combined with what the recording can identify,
  taken as a profile: the model is refitted with F_S, F_C, omega_s and F_v held within the
  tolerance (bounds), and the refit is implausible when holding them costs the held-out gap
  more than PROFILE_FACTOR times the free refit's gap plus FLOOR_FACTOR null floors, or when
  omega_s lands on a bound of its fit. A parameter outside the tolerance whose holding costs
  nothing is only weakly identified (omega_s on a probe whose slowest hold is 0.5 rps), and
  is reported as such, not flagged.
"""

from __future__ import annotations

import math

import numpy as np

from stribeck.core.diagnosis import data
from stribeck.core.diagnosis.data import Recording
from stribeck.core.diagnosis.nominal import DATASHEET, J_PRIME, NominalFit, gap_ms

REMAINING_SHARE = 0.5
"""outside the catalogue when more than this share of the refit model's gap remains ..."""
FLOOR_FACTOR = 3.0
"""... and it is more than this many null floors"""
UNIT_TOLERANCE = 0.05
"""a unit's friction parameters lie within this fraction of the datasheet's (UnitSpread.limit)"""
PROFILE_FACTOR = 1.0
"""holding the parameters to their tolerance may cost up to this many times the free refit's
held-out gap (plus FLOOR_FACTOR null floors) before the free refit counts as implausible"""
OMEGA_S_BOUNDS_RPS = (0.03, 3.0)
"""the range omega_s is fitted over (nominal.fit_nominal's scan) [rps]"""
PARAMS = ("F_S_A", "F_C_A", "omega_s_rps", "F_v_A_per_rps")
_LEVELS = ("F_S_A", "F_C_A")
OWNS = {
    "direction_asymmetry": ("F_S_A", "F_C_A", "F_v_A_per_rps"),
    "position_friction": _LEVELS,
    "thermal_drift": ("F_v_A_per_rps",),
    "dynamic_friction": ("F_S_A", "omega_s_rps"),
    "payload": (),
    "cogging": (),
}
"""the nominal parameters a found effect may legitimately move (its own parametrisation shifts
them: a direction asymmetry raises one direction's levels, a drift the cold F_v). Effects read
on another channel (string, backlash, lag, delay, encoder) own all four: their u model refits
the friction its own way, and the motor-side inverse dynamics cannot say what the carriage's
friction is. Parameters owned by a found effect are not checked."""


def _columns(omega: np.ndarray, omega_s: float) -> np.ndarray:
    """Tustin regressors with F_S, F_C, F_v and the offset as coefficients (box bounds apply)."""
    s = np.sign(omega)
    e = np.exp(-((omega / omega_s) ** 2))
    return np.column_stack([s * e, s * (1.0 - e), omega, np.ones_like(omega)])


def held_refit(
    rec: Recording, u: np.ndarray, free_omega_s_rps: float, hold=PARAMS, tol: float = UNIT_TOLERANCE
) -> NominalFit:
    """The nominal model refitted on the fitting part with the parameters ``hold`` kept within
    ``tol`` of the datasheet's (bounded least squares; omega_s scanned within its band, or held
    at the free refit's ``free_omega_s_rps`` when it is not held)."""
    from scipy.optimize import lsq_linear

    m = rec.fit & data.moving_mask(rec.omega, rec.rate_hz, guard=0)
    w, y = rec.omega[m], u[m] - J_PRIME * rec.domega[m]
    ds = DATASHEET
    lo, hi = np.full(4, -np.inf), np.full(4, np.inf)
    for k, p in enumerate(("F_S_A", "F_C_A", "F_v_A_per_rps")):
        if p in hold:
            v = getattr(ds, p)
            lo[k], hi[k] = v * (1 - tol), v * (1 + tol)
    held_ws = "omega_s_rps" in hold
    grid = ds.omega_s_rps * np.linspace(1 - tol, 1 + tol, 5) if held_ws else np.array([free_omega_s_rps])
    best = None
    for ws in grid:
        X = _columns(w, ws)
        sc = np.abs(X).max(axis=0)
        res = lsq_linear(X / sc, y, bounds=(lo * sc, hi * sc), method="bvls")
        cost = float(np.mean((y - (X / sc) @ res.x) ** 2))
        if best is None or cost < best[0]:
            best = (cost, ws, res.x / sc)
    _, ws, c = best
    return NominalFit(float(c[0]), float(c[1]), float(ws), float(c[2]), float(c[3]), {}, math.nan, math.nan)


def plausibility(rec: Recording, u: np.ndarray, free: NominalFit, floor: float | None, found=()) -> dict:
    """Is the free refit (of ``u``, the found effects taken out) within the tolerances, or do the
    data push it outside them? ``floor``: the null floor of the gap metric [A^2]; ``found``: the
    names of the found effects (the parameters they own are not checked, see OWNS)."""
    fl = floor or 0.0
    owned = {p for n in found for p in OWNS.get(n, PARAMS)}
    checked = tuple(p for p in PARAMS if p not in owned)
    g_free = gap_ms(rec, free.predict(rec.omega, rec.domega) + (rec.u - u))
    held = held_refit(rec, u, free.omega_s_rps, hold=checked)
    g_held = gap_ms(rec, held.predict(rec.omega, rec.domega) + (rec.u - u))
    allowed = (1.0 + PROFILE_FACTOR) * g_free + FLOOR_FACTOR * fl
    moved = []
    for p in checked:
        v, d = getattr(free, p), getattr(DATASHEET, p)
        rel = v / d - 1.0
        on_bound = p == "omega_s_rps" and (v <= OMEGA_S_BOUNDS_RPS[0] * 1.001 or v >= OMEGA_S_BOUNDS_RPS[1] * 0.999)
        if abs(rel) <= UNIT_TOLERANCE and not on_bound:
            continue
        one = held_refit(rec, u, free.omega_s_rps, hold=(p,))
        g_one = gap_ms(rec, one.predict(rec.omega, rec.domega) + (rec.u - u))
        moved.append({
            "parameter": p,
            "refit": float(v),
            "datasheet": float(d),
            "ratio": float(v / d),
            "on_bound": bool(on_bound),
            "tolerance": UNIT_TOLERANCE,
            "held_gap_cost": float(g_one / g_free - 1.0) if g_free > 0 else None,
            "identified": bool(on_bound or g_one > allowed),
        })  # fmt: skip
    implausible = bool(checked) and bool(g_held > allowed or any(m["on_bound"] for m in moved))
    return {
        "implausible": implausible,
        "checked": list(checked),
        "moved": moved,
        "gap_free": float(g_free),
        "gap_held": float(g_held),
        "held_refit": {p: float(getattr(held, p)) for p in (*PARAMS, "offset_A")},
        "rule": (
            f"implausible when holding F_S, F_C, omega_s, F_v within {UNIT_TOLERANCE:.0%} of the datasheet"
            f" costs the held-out gap more than {1 + PROFILE_FACTOR:g}x the free refit's + {FLOOR_FACTOR:g} null"
            " floors, or omega_s is on a bound of its fit"
        ),
        "held": held,
    }


def held_scores(rec: Recording, cands: dict, held: NominalFit) -> dict:
    """Each additive u-channel candidate scored against ``held``, the nominal model refitted with
    F_S, F_C, omega_s and F_v within the tolerances: its regressors (at the grid point its own fit
    chose) fitted, with an offset, to what the held model leaves on the fitting part, and
    ``heldout_shrink_held`` = 1 - its held-out gap / the held model's. A free refit that swallows
    an effect leaves the candidates little to close against it; against the held refit the one
    it swallowed closes what was swallowed. Candidates without such regressors get None: those
    read on another channel (string, gear, lag, delay, encoder), and the bristles, whose
    regressors refit the whole friction curve (against the held refit they would take up any
    gap in it: 97 % of a drag's). Returns {"gap_held_refit": A^2, "shrink": {name: shrink}}."""
    u_held = held.predict(rec.omega, rec.domega)
    g0 = gap_ms(rec, u_held)
    m = rec.fit & rec.moving
    out = {}
    for name, f in cands.items():
        cols = f.extra.get("columns") if f.channel == "u" else None
        if cols is None or f.extra.get("correction") is None or g0 <= 0:
            out[name] = None
            continue
        X = np.column_stack([cols.reshape(rec.n, -1), np.ones(rec.n)])
        coef, *_ = np.linalg.lstsq(X[m], (rec.u - u_held)[m], rcond=None)
        out[name] = float(1.0 - gap_ms(rec, u_held + X @ coef) / g0)
    return {"gap_held_refit": float(g0), "shrink": out}


def _moved_text(m: dict) -> str:
    name = {"F_S_A": "F_S", "F_C_A": "F_C", "omega_s_rps": "omega_s", "F_v_A_per_rps": "F_v"}[m["parameter"]]
    unit = {"F_S_A": "A", "F_C_A": "A", "omega_s_rps": "rps", "F_v_A_per_rps": "A/rps"}[m["parameter"]]
    s = f"{name} {m['refit']:.3g} {unit} against {m['datasheet']:.3g} ({m['ratio']:.2f}x)"
    return s + (", on its fit's bound" if m["on_bound"] else "")


def verdict(
    found: list[str],
    ms_nom: float,
    ms_after: float,
    floor: float | None,
    plaus: dict,
    rem: dict,
    held_shrink=None,
    groups=(),
) -> dict:
    """The verdict's fields and its sentence (see the module docstring); ``held_shrink``: each
    candidate's ``heldout_shrink_held`` (:func:`held_scores`); ``groups``: what the recording
    cannot tell from the found effects (:func:`~.groups.alike`), said after them."""
    from stribeck.core.diagnosis.groups import alike_text
    from stribeck.core.diagnosis.remainder import describe

    share = 1.0 - ms_after / ms_nom if ms_nom > 0 else 0.0
    remains = ms_after > REMAINING_SHARE * ms_nom and (floor is None or ms_after > FLOOR_FACTOR * floor)
    outside = bool(remains or plaus["implausible"])
    why = []
    if remains:
        f = "" if floor is None else f", {ms_after / floor:.1f}x the null floor"
        if found:
            why.append(f"{1 - share:.0%} of the refit model's gap remains after the found effects{f}")
        else:
            why.append(f"no catalogue effect is significant and admitted, and the refit model's gap remains{f}")
    if plaus["implausible"]:
        named = [m for m in plaus["moved"] if m["identified"]] or plaus["moved"]
        moved = "; ".join(_moved_text(m) for m in named) or "the parameters together"
        why.append(f"the refit absorbed it: {moved} (tolerance {UNIT_TOLERANCE:.0%})")
    scored = {n: v for n, v in (held_shrink or {}).items() if v is not None}
    best_held = max(scored.items(), key=lambda kv: kv[1]) if scored else None
    if plaus["implausible"] and best_held is not None:
        why.append(
            f"against the refit held to the tolerances the best candidate, {best_held[0]}, closes"
            f" {best_held[1]:.0%} of its gap"
        )
    if outside and found:  # a known effect beside an unknown one: both said
        text = f"explained in part by {' + '.join(found)} ({share:.0%}){alike_text(groups)}; the rest is not"
        text += f" in the catalogue: {describe(rem)}"
    elif outside:
        text = f"not in the catalogue: the remainder is {describe(rem)}"
    elif found:
        text = f"explained by {' + '.join(found)} ({share:.0%}){alike_text(groups)}"
    else:
        text = "no gap beyond the noise floor: the re-identified nominal model explains the recording"
    return {
        "text": text,
        "outside_catalogue": outside,
        "explained_share": float(share),
        "why": why,
        "null_floor": floor,
        "thresholds": {"remaining_share": REMAINING_SHARE, "floor_factor": FLOOR_FACTOR},
        "best_against_held_refit": None if best_held is None else {"name": best_held[0], "shrink": best_held[1]},
    }
