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
from stribeck.server.commands import (
    AdaptationPatch,
    GainsPatch,
    NetworkPatch,
    ParamsPatch,
    adaptation_refusal,
    informed_refusal,
    pruned_refusal,
)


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
    values are inconsistent (nothing is changed then: settings are immutable). The parts are
    merged in the order below, so the first inconsistent one is the one reported."""
    controller = p.controller if p.controller is not None else s.controller
    why = informed_refusal(controller, s.informed is not None) or adaptation_refusal(p.adaptation, controller)
    if why:
        raise ParameterError(why)
    out: dict = {"controller": controller} if p.controller is not None else {}
    out |= _adaptation_part(s, p.adaptation, controller)
    if p.gains is not None:
        out["gains"] = _gains_after(s.gains, p.gains)
    if p.network is not None:
        out |= _network_part(s.weights, p.network, p.adaptation)
    if p.reference is not None:
        out["reference_doc"] = p.reference.model_dump()
        _ = replace(s, reference_doc=out["reference_doc"]).reference  # builds it: validates
    out |= {k: getattr(p, k) for k in ("speed", "u_ref_A") if getattr(p, k) is not None}
    if p.limits is not None:
        out["limits"] = _set(s.limits, p.limits.model_dump())
    if p.rig is not None:
        out["rig_doc"] = p.rig.model_dump(exclude_none=True)
        _standin(json.dumps(out["rig_doc"], sort_keys=True))  # builds it: validates
    return replace(s, **out)


def _adaptation_part(s: LiveSettings, pa: AdaptationPatch | None, controller: str) -> dict:
    """The adaptation after the patch ``pa`` with ``controller`` the one after it: its switch
    belongs to nfl_adaptive (on with it, off without), and weights the patch gives go into the
    bounds, as the loop takes them."""
    out: dict = {}
    a = s.adaptation
    if controller != s.controller:
        a = replace(a, enabled=controller == "nfl_adaptive")
    if pa is not None:
        a = adaptation_after(a, pa)
        if pa.W2_A is not None:
            out["adapted_W2_A"] = tuple(float(v) for v in np.clip(pa.W2_A, a.W2_min_A, a.W2_max_A))
    if a != s.adaptation:
        out["adaptation"] = a
    return out


def _gains_after(gains: dict, pg: GainsPatch) -> dict:
    """Each controller's gains with the patch's values for it."""
    gains = dict(gains)
    for name in ("pid", "pi", "nfl", "nfl_adaptive", "lugre"):
        part = getattr(pg, name)
        if part is not None:
            gains[name] = _set(gains[name], part.model_dump())
    return gains


def _network_part(w: NetworkWeights, n: NetworkPatch, pa: AdaptationPatch | None) -> dict:
    """The weights ``w`` with the patch's matrices, then its element edits, in order; a new W2
    restarts nfl_adaptive from it, unless the patch's adaptation gives its weights."""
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
    out: dict = {"weights": make_weights(arrays["W1"], arrays["W2"], arrays["mask"])}
    if not np.array_equal(out["weights"].W2, w.W2) and (pa is None or pa.W2_A is None):
        out["adapted_W2_A"] = None  # a new network: nfl_adaptive goes on from its W2
    return out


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
