"""The patch of the live settings (``PATCH /api/params``, the panel's edits), with its parts:
gains, network weights, adaptation, reference, trip limits, the rig; and why a patch that
validates may still be refused (:func:`adaptation_refusal`, :func:`pruned_refusal`,
:func:`informed_refusal`)."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import Field, create_model, model_validator

from stribeck.core.control import GAIN_RANGES, GAIN_UNITS
from stribeck.core.names import CONTROLLERS
from stribeck.core.params import NOMINAL_RIG, W1_LIMIT_PER_RPS, W2_LIMIT_A
from stribeck.core.standin import CATALOGUE
from stribeck.server.commands.base import Strict


def _gains_model(controller: str) -> type[Strict]:
    fields: dict[str, Any] = {
        name: (float | None, Field(None, ge=lo, le=hi, description=f"[{GAIN_UNITS[controller][name]}] in [{lo}, {hi}]"))
        for name, (lo, hi) in GAIN_RANGES[controller].items()
    }
    name = {"nfl_adaptive": "NFLAdaptive", "lugre": "LuGre"}.get(controller, controller.upper())
    return create_model(f"{name}GainsPatch", __base__=Strict, **fields)  # the name of its variable: pickled


PIDGainsPatch = _gains_model("pid")
PIGainsPatch = _gains_model("pi")
NFLGainsPatch = _gains_model("nfl")
NFLAdaptiveGainsPatch = _gains_model("nfl_adaptive")
LuGreGainsPatch = _gains_model("lugre")


class GainsPatch(Strict):
    pid: PIDGainsPatch | None = None  # type: ignore[valid-type]
    pi: PIGainsPatch | None = None  # type: ignore[valid-type]
    nfl: NFLGainsPatch | None = None  # type: ignore[valid-type]
    nfl_adaptive: NFLAdaptiveGainsPatch | None = None  # type: ignore[valid-type]
    lugre: LuGreGainsPatch | None = None  # type: ignore[valid-type]


W1_LIMIT, W2_LIMIT = W1_LIMIT_PER_RPS, W2_LIMIT_A
U_REF_LIMIT_A = NOMINAL_RIG.i_max_A
"""|open-loop current reference| bound [A]: the amplifier's clamp"""
W1Value = Annotated[float, Field(ge=-W1_LIMIT, le=W1_LIMIT, description="input weight [1/rps]")]
W2Value = Annotated[float, Field(ge=-W2_LIMIT, le=W2_LIMIT, description="output weight [A]")]
MaskValue = Literal[0, 1]


class WeightItem(Strict):
    """One element of the network: ``W1[row][col]`` [1/rps], ``W2[row]`` [A] or
    ``mask[row][col]`` (0 pruned, 1 in use). Elements are merged into the weights in use on
    the loop thread, so two edits of different elements from two pages both land."""

    which: Literal["W1", "W2", "mask"]
    row: int = Field(ge=0, le=2, description="neuron: 0 Stribeck, 1 viscous, 2 sign")
    col: int | None = Field(None, ge=0, le=1, description="input: 0 omega_k, 1 omega_k-1 (W1 and mask)")
    value: float

    @model_validator(mode="after")
    def _fits(self):
        if (self.col is None) != (self.which == "W2"):
            raise ValueError(f"{self.which} needs {'no col' if self.which == 'W2' else 'row and col'}")
        limit = {"W1": W1_LIMIT, "W2": W2_LIMIT}.get(self.which)
        if limit is not None and not -limit <= self.value <= limit:
            raise ValueError(f"{self.which}[{self.row}] = {self.value} is outside +-{limit:g}")
        if self.which == "mask" and self.value not in (0, 1):
            raise ValueError("a mask element is 0 or 1")
        return self


W1Matrix = Annotated[
    list[Annotated[list[W1Value], Field(min_length=2, max_length=2)]], Field(min_length=3, max_length=3)
]
W2Triple = Annotated[list[W2Value], Field(min_length=3, max_length=3)]
MaskMatrix = Annotated[
    list[Annotated[list[MaskValue], Field(min_length=2, max_length=2)]], Field(min_length=3, max_length=3)
]


class NetworkPatch(Strict):
    """Rows: Stribeck, viscous, sign neuron; columns: omega_k, omega_{k-1}. Whole matrices,
    and/or ``items`` (single elements, applied after them, in order)."""

    W1: W1Matrix | None = None
    W2: W2Triple | None = None
    mask: MaskMatrix | None = None
    items: Annotated[list[WeightItem], Field(min_length=1, max_length=12)] | None = None


class AdaptationPatch(Strict):
    """``nfl_adaptive``'s adaptation (RLS on the output weights W2, ``stribeck.core.control.adaptive``).
    ``enabled`` is on only with the controller nfl_adaptive: choosing it switches adaptation on,
    leaving it switches it off, and asking for it with another controller is refused (422)."""

    enabled: bool | None = Field(None, description="adapt while tracking; off: the weights stay as adapted")
    forgetting: float | None = Field(None, gt=0.0, le=1.0, description="forgetting factor lambda, 0 < lambda <= 1")
    W2_min_A: W2Triple | None = Field(None, description="lower bounds of the adapted W2 [A]")
    W2_max_A: W2Triple | None = Field(None, description="upper bounds of the adapted W2 [A]")
    deadband_rps: float | None = Field(None, ge=0.0, le=10.0, description="no adaptation below this |omega| [rps]")
    W2_A: W2Triple | None = Field(
        None,
        description="the adapted output weights [A]: adaptation goes on from these (a saved set's), "
        "clipped into the bounds",
    )


def adaptation_refusal(adaptation: AdaptationPatch | None, controller: str | None) -> str | None:
    """Why asking ``adaptation`` of ``controller`` (the one after the patch) is refused, or None."""
    if adaptation is None or controller == "nfl_adaptive":
        return None
    if adaptation.enabled:
        return (
            f"adaptation runs in the controller nfl_adaptive, not {controller}: "
            'choose it (PATCH {"controller": "nfl_adaptive"}) and adaptation is on'
        )
    return None


def pruned_refusal(network: NetworkPatch | None, mask_now) -> str | None:
    """Why ``network`` (a patch of the weights whose mask is ``mask_now``, 3x2 of 0/1) is refused,
    or None: an element edit of a W1 weight that is pruned after the patch would be masked to 0
    and change nothing."""
    if network is None or not network.items:
        return None
    mask = [[int(v) for v in row] for row in (network.mask if network.mask is not None else mask_now)]
    for it in network.items:
        if it.which == "mask":
            mask[it.row][it.col] = int(it.value)
    for it in network.items:
        if it.which == "W1" and not mask[it.row][it.col]:
            return (
                f"W1[{it.row}][{it.col}] is pruned (mask[{it.row}][{it.col}] = 0): a value there changes nothing; "
                f"set mask[{it.row}][{it.col}] to 1 first (or in the same patch)"
            )
    return None


def informed_refusal(controller: str | None, has_compensation: bool) -> str | None:
    """Why choosing ``controller`` is refused while nfl_informed has no compensation, or None."""
    if controller == "nfl_informed" and not has_compensation:
        return (
            "nfl_informed needs a compensation from a diagnosis first: POST /api/diagnoses/{id}/compensate "
            "(the Diagnose tab's 'Compensate in the controller')"
        )
    return None


class PaperRef(Strict):
    kind: Literal["paper"]


class SineRef(Strict):
    kind: Literal["sine"]
    amplitude_rps: float = Field(12.0, ge=-25.0, le=25.0, description="[rps]")
    frequency_rad_s: float = Field(2.5, gt=0.0, le=200.0, description="[rad/s]")


class ConstantRef(Strict):
    kind: Literal["constant"]
    value_rps: float = Field(0.0, ge=-25.0, le=25.0, description="[rps]")


class StepRef(Strict):
    kind: Literal["step"]
    value_rps: float = Field(1.0, ge=-25.0, le=25.0, description="[rps]")
    at_s: float = Field(0.0, ge=0.0, le=1e4, description="[s] after the start of tracking")


Reference = Annotated[PaperRef | SineRef | ConstantRef | StepRef, Field(discriminator="kind")]


class LimitsPatch(Strict):
    overspeed_rps: float | None = Field(None, gt=0.0, le=200.0, description="[rps]")
    following_error_rps: float | None = Field(None, gt=0.0, le=100.0, description="[rps]")
    following_error_s: float | None = Field(None, gt=0.0, le=60.0, description="[s]")
    saturation_s: float | None = Field(None, gt=0.0, le=600.0, description="[s]")
    travel_limit_m: float | None = Field(None, gt=0.0, le=0.15, description="soft travel limit [m]")


Controller = Literal[CONTROLLERS]
Speed = Literal["1", "10", "max"]


EffectName = Literal[tuple(CATALOGUE)]
EffectParams = dict[Annotated[str, Field(max_length=40)], float | int | str]


class RigPatch(Strict):
    """Which rig the loop simulates: the nominal one, or the stand-in with a scenario and/or
    effects (effects replace the scenario's effect of the same name). Parameters of each effect
    as in ``stribeck.core.standin.effects``; validated by building the rig."""

    fidelity: Literal["nominal", "standin"]
    scenario: Annotated[str, Field(max_length=64, pattern=r"^[A-Za-z0-9_-]+$")] | None = None
    effects: Annotated[dict[EffectName, EffectParams], Field(max_length=11)] | None = None
    seed: int | None = Field(None, ge=0, le=2**31 - 1, description="unit spread; none: the datasheet's unit")


class ParamsPatch(Strict):
    """Partial update of the live settings; fields left out keep their values."""

    controller: Controller | None = None
    gains: GainsPatch | None = None
    network: NetworkPatch | None = None
    reference: Reference | None = None
    speed: Speed | None = Field(None, description="x1, x10 or as fast as possible")
    u_ref_A: float | None = Field(
        None, ge=-U_REF_LIMIT_A, le=U_REF_LIMIT_A, description="open-loop current reference [A]"
    )
    limits: LimitsPatch | None = None
    rig: RigPatch | None = Field(None, description="switch the simulated rig, live")
    adaptation: AdaptationPatch | None = Field(None, description="nfl_adaptive's adaptation")

    @model_validator(mode="after")
    def _adapt_nfl_only(self):
        if self.controller is not None:  # a controller in the same patch: refused here already (422)
            why = adaptation_refusal(self.adaptation, self.controller)
            if why:
                raise ValueError(why)
        return self
