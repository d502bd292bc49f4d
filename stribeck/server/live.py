"""The live settings of the loop (what a user changes while it runs) and the pure merge of
a validated patch into them. Owned by the loop thread; everyone else sees JSON snapshots."""

from __future__ import annotations

import json
from dataclasses import dataclass, field, fields, replace
from functools import lru_cache

import numpy as np

from stribeck.core.control import LuGreGains, NFLAdaptiveGains, NFLGains, PIDGains, PIGains
from stribeck.core.errors import ParameterError
from stribeck.core.experiments.informed import Informed
from stribeck.core.network.model import PAPER_WEIGHTS, make_weights
from stribeck.core.params import (
    ADAPTATION,
    GAIN_SETS,
    IDENTIFY_PI_GAINS,
    TRIP_LIMITS,
    AdaptationSettings,
    NetworkWeights,
    TripLimits,
)
from stribeck.core.reference import make_reference
from stribeck.core.standin import make_effect
from stribeck.core.standin.scenarios import build_standin
from stribeck.server.commands import AdaptationPatch, ParamsPatch, adaptation_refusal, informed_refusal, pruned_refusal


def _default_gains() -> dict:
    sim = GAIN_SETS["sim"]
    return {
        "pid": sim["pid"],
        "pi": IDENTIFY_PI_GAINS,
        "nfl": sim["nfl"],
        "nfl_adaptive": sim["nfl_adaptive"],
        "lugre": sim["lugre"],
    }


ADAPTATION_OFF = replace(ADAPTATION, enabled=False)
"""the server starts with the NFL: adaptation off until nfl_adaptive is chosen"""


@dataclass(frozen=True)
class LiveSettings:
    controller: str = "nfl"
    gains: dict[str, PIDGains | PIGains | NFLGains | NFLAdaptiveGains | LuGreGains] = field(
        default_factory=_default_gains
    )
    weights: NetworkWeights = PAPER_WEIGHTS
    reference_doc: dict = field(default_factory=lambda: {"kind": "paper"})
    speed: str = "1"
    u_ref_A: float = 0.0
    limits: TripLimits = TRIP_LIMITS
    rig_doc: dict = field(default_factory=lambda: {"fidelity": "nominal"})
    adaptation: AdaptationSettings = ADAPTATION_OFF
    """nfl_adaptive's adaptation; ``enabled`` only while nfl_adaptive is the controller"""
    adapted_W2_A: tuple | None = None
    """the weights nfl_adaptive goes on from [A] (the last adapted, or a set's); None: the network's W2"""
    informed: Informed | None = None
    """nfl_informed's compensation from a diagnosis (SetInformedOp); None: none yet"""

    @property
    def standin(self):
        """The stand-in of ``rig_doc`` (None for the nominal rig)."""
        return _standin(json.dumps(self.rig_doc, sort_keys=True))

    @property
    def reference(self):
        doc = dict(self.reference_doc)
        return make_reference(doc.pop("kind"), **doc)

    @property
    def speed_factor(self) -> float | None:
        """wall-clock pacing factor; None = as fast as possible"""
        return None if self.speed == "max" else float(self.speed)


@lru_cache(maxsize=16)
def _standin(doc_json: str):
    doc = json.loads(doc_json)
    if doc["fidelity"] == "nominal":
        if doc.get("scenario") or doc.get("effects"):
            raise ParameterError("a scenario or effects need fidelity 'standin'")
        return None
    effects = tuple(make_effect(k, **v) for k, v in (doc.get("effects") or {}).items())
    seed = doc.get("seed")
    return build_standin(doc.get("scenario"), effects, seed=seed, spread=seed is not None, noise=False)


def _set(obj, updates: dict):
    updates = {k: v for k, v in updates.items() if v is not None}
    return replace(obj, **updates) if updates else obj


def adaptation_after(a: AdaptationSettings, pa: AdaptationPatch) -> AdaptationSettings:
    """``a`` with the patch's values; ParameterError where they do not fit together (a lower
    bound above its upper one, the patch's or the other's as it is)."""
    upd = {k: getattr(pa, k) for k in ("enabled", "forgetting", "deadband_rps") if getattr(pa, k) is not None}
    upd |= {k: tuple(getattr(pa, k)) for k in ("W2_min_A", "W2_max_A") if getattr(pa, k) is not None}
    return replace(a, **upd)  # validates (bounds in order)


def adaptation_from_doc(doc: dict) -> AdaptationSettings:
    """The settings of a params document's ``adaptation`` (``params_doc``)."""
    keys = ("enabled", "forgetting", "deadband_rps")
    return AdaptationSettings(
        **{k: doc[k] for k in keys}, W2_min_A=tuple(doc["W2_min_A"]), W2_max_A=tuple(doc["W2_max_A"])
    )


def apply_patch(s: LiveSettings, p: ParamsPatch) -> LiveSettings:
    """A new LiveSettings with ``p`` merged in; raises core's ParameterError if the merged
    values are inconsistent (nothing is changed then: settings are immutable)."""
    out = {}
    if p.controller is not None:
        out["controller"] = p.controller
    controller = out.get("controller", s.controller)
    why = informed_refusal(controller, s.informed is not None) or adaptation_refusal(p.adaptation, controller)
    if why:
        raise ParameterError(why)
    a = s.adaptation
    if controller != s.controller:  # the switch belongs to nfl_adaptive: on with it, off without
        a = replace(a, enabled=controller == "nfl_adaptive")
    if p.adaptation is not None:
        a = adaptation_after(a, p.adaptation)
        if p.adaptation.W2_A is not None:  # into the bounds, as the loop takes them
            out["adapted_W2_A"] = tuple(float(v) for v in np.clip(p.adaptation.W2_A, a.W2_min_A, a.W2_max_A))
    if a != s.adaptation:
        out["adaptation"] = a
    if p.gains is not None:
        gains = dict(s.gains)
        for name in ("pid", "pi", "nfl", "nfl_adaptive", "lugre"):
            part = getattr(p.gains, name)
            if part is not None:
                gains[name] = _set(gains[name], part.model_dump())
        out["gains"] = gains
    if p.network is not None:
        w = s.weights
        n = p.network
        why = pruned_refusal(n, w.mask)
        if why:
            raise ParameterError(why)
        arrays = {
            "W1": np.array(n.W1 if n.W1 is not None else w.W1, dtype=float),
            "W2": np.array(n.W2 if n.W2 is not None else w.W2, dtype=float),
            "mask": np.array(n.mask if n.mask is not None else w.mask, dtype=int),
        }
        for it in n.items or ():
            arrays[it.which][(it.row,) if it.col is None else (it.row, it.col)] = it.value
        out["weights"] = make_weights(arrays["W1"], arrays["W2"], arrays["mask"])
        if not np.array_equal(out["weights"].W2, w.W2) and (p.adaptation is None or p.adaptation.W2_A is None):
            out["adapted_W2_A"] = None  # a new network: nfl_adaptive goes on from its W2
    if p.reference is not None:
        out["reference_doc"] = p.reference.model_dump()
        _ = replace(s, reference_doc=out["reference_doc"]).reference  # builds it: validates
    if p.speed is not None:
        out["speed"] = p.speed
    if p.u_ref_A is not None:
        out["u_ref_A"] = p.u_ref_A
    if p.limits is not None:
        out["limits"] = _set(s.limits, p.limits.model_dump())
    if p.rig is not None:
        out["rig_doc"] = p.rig.model_dump(exclude_none=True)
        _standin(json.dumps(out["rig_doc"], sort_keys=True))  # builds it: validates
    return replace(s, **out)


def settings_doc(s: LiveSettings) -> dict:
    """The complete settings as a ParamsPatch-shaped document (state, parameter sets)."""
    return {
        "controller": s.controller,
        "gains": {name: {f.name: getattr(g, f.name) for f in fields(g)} for name, g in s.gains.items()},
        "network": {
            "W1": s.weights.W1.tolist(),
            "W2": s.weights.W2.tolist(),
            "mask": s.weights.mask.astype(int).tolist(),
        },
        "reference": dict(s.reference_doc),
        "speed": s.speed,
        "u_ref_A": s.u_ref_A,
        "limits": {f.name: getattr(s.limits, f.name) for f in fields(s.limits)},
        "rig": dict(s.rig_doc),
        "adaptation": {
            "enabled": s.adaptation.enabled,
            "forgetting": s.adaptation.forgetting,
            "W2_min_A": list(s.adaptation.W2_min_A),
            "W2_max_A": list(s.adaptation.W2_max_A),
            "deadband_rps": s.adaptation.deadband_rps,
            "W2_A": list(s.adapted_W2_A) if s.adapted_W2_A is not None else s.weights.W2.tolist(),
        },
    }
