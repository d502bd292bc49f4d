"""What a diagnosis returns: :class:`Diagnosis`, its JSON (``to_json()``, the document of
``stribeck diagnose --json``, the API's job result and the report), and the signals the report's
figures draw (:class:`Series`), which stay out of the JSON."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True, slots=True)
class Series:
    """The signals behind the report's figures and the panel's plots, one value per sample of
    the prepared recording (the simulated ones may be a few samples shorter)."""

    t: np.ndarray
    """time [s]"""
    omega: np.ndarray
    """measured velocity [rps]"""
    u: np.ndarray
    """commanded current [A]"""
    theta: np.ndarray | None
    """motor angle [rev], None where the recording has none"""
    x: np.ndarray | None
    """carriage position [m], None where the recording has none"""
    moving: np.ndarray
    """the samples the gap metric reads (bool)"""
    fit: np.ndarray
    """the fitting part (bool); the rest is held out"""
    u_nominal: np.ndarray
    """the re-identified nominal model's prediction of u [A]"""
    u_after: np.ndarray
    """... with the found effects [A]"""
    omega_sim_before: np.ndarray | None = None
    """the closed loop re-simulated with the nominal model [rps], None without the closed loop"""
    omega_sim_after: np.ndarray | None = None
    """... with the found effects [rps]"""


def clean(v):
    """``v`` as JSON holds it: containers copied, tuples as lists, numpy scalars as Python
    numbers, non-finite floats as None."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: clean(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [clean(x) for x in v]
    if isinstance(v, np.generic):
        return clean(v.item())
    return v


@dataclass(frozen=True, slots=True)
class Diagnosis:
    """The diagnosis of one recording. Shares are fractions of the gap (0-1), gaps mean squares
    of the current residual [A^2]; the nested parts are the JSON's objects as they are.
    ``series`` (with ``diagnose(keep_series=True)``) is not part of the JSON."""

    verdict: dict
    """which known effects explain the gap, or what remains outside the catalogue"""
    remainder: dict
    """what the found effects leave, in named physical terms"""
    plausibility: dict
    """whether the re-identified model stayed within the unit's tolerances"""
    second_effect_candidates: list[dict]
    """each second effect weighed beside the first one found"""
    found: tuple[str, ...]
    """the effects found, in the order they were found"""
    found_effects: list[dict]
    """... each with its fitted parameters, the gap's shrink once it is added and the catalogue
    effect it stands for: what the verdict, the report, the panel's "Apply found effects" and
    "Compensate" all read"""
    inseparable: list[dict]
    """per found effect, the candidates this recording cannot tell from it (:func:`~.groups.alike`)"""
    effects: list[dict]
    """every candidate fitted, significant ones first, by score"""
    gap: dict
    """the gap metric before and after the found effects"""
    locations: list[dict]
    """where the gap lies: the locations whose share most exceeds their share of the samples"""
    location_map: list[dict]
    """every location's share of the nominal model's gap"""
    locations_after: list[dict]
    """... of the gap left after the found effects"""
    nominal: dict
    """the datasheet's model and the re-identified one"""
    not_excited: list[dict]
    """effects this recording cannot reveal, with the reason"""
    recording: dict
    """what was diagnosed"""
    noise_floor: str
    """how the noise floor was measured: "null recording" or "time-shifted surrogates\""""
    closed_loop: dict | None
    """the closed loop re-simulated before and after, None without a protocol or when not asked"""
    limits: list[dict]
    """what the diagnosis could not do on this recording, why, and what it did instead"""
    elapsed_s: float
    """wall time of the diagnosis [s]"""
    series: Series | None = field(default=None, repr=False, compare=False)

    @property
    def top_effect(self) -> str | None:
        return self.found[0] if self.found else None

    @property
    def outside_catalogue(self) -> bool:
        return self.verdict["outside_catalogue"]

    @property
    def explained_share(self) -> float | None:
        return self.verdict["explained_share"]

    def to_json(self) -> dict:
        """The JSON document (a fresh copy: the caller may add to it)."""
        return clean(
            {
                "verdict": self.verdict,
                "outside_catalogue": self.outside_catalogue,
                "explained_share": self.explained_share,
                "remainder": self.remainder,
                "plausibility": self.plausibility,
                "second_effect_candidates": self.second_effect_candidates,
                "top_effect": self.top_effect,
                "found": list(self.found),
                "found_effects": self.found_effects,
                "inseparable": self.inseparable,
                "effects": self.effects,
                "gap": self.gap,
                "locations": self.locations,
                "location_map": self.location_map,
                "locations_after": self.locations_after,
                "nominal": self.nominal,
                "not_excited": self.not_excited,
                "recording": self.recording,
                "noise_floor": self.noise_floor,
                "closed_loop": self.closed_loop,
                "limits": self.limits,
                "elapsed_s": self.elapsed_s,
            }
        )
