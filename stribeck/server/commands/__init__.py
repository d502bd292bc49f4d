"""Every command that reaches the loop, as pydantic models: the one place where input from
REST, the websocket and the panel is validated (types, finiteness, ranges, unknown fields).

Ranges and units come from ``core`` (gain ranges, network limits, trip limits), so the
OpenAPI page at /docs shows each field with its unit and range.

Every model is imported from here; they live in :mod:`~stribeck.server.commands.params` (the
settings' patch and its parts), :mod:`~stribeck.server.commands.capture` (a capture's request)
and this module (modes, operations, the compensation, the websocket message), on the shared
base of :mod:`~stribeck.server.commands.base`.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from stribeck.core.experiments.informed import FEED_FORWARD
from stribeck.core.names import MODES
from stribeck.core.params import NOMINAL_RIG
from stribeck.server.commands.base import MAX_PENDING_COMMANDS, CommandError, LoopBusyError, Strict
from stribeck.server.commands.capture import (
    ArmCaptureOp,
    CancelCaptureOp,
    CaptureRequest,
    CycleTrigger,
    ImmediateTrigger,
    LevelTrigger,
    ModeTrigger,
    SignalName,
    Trigger,
)
from stribeck.server.commands.params import (
    U_REF_LIMIT_A,
    W1_LIMIT,
    W2_LIMIT,
    AdaptationPatch,
    ConstantRef,
    Controller,
    EffectName,
    EffectParams,
    GainsPatch,
    LimitsPatch,
    LuGreGainsPatch,
    MaskMatrix,
    NetworkPatch,
    NFLAdaptiveGainsPatch,
    NFLGainsPatch,
    PaperRef,
    ParamsPatch,
    PIDGainsPatch,
    PIGainsPatch,
    Reference,
    RigPatch,
    SineRef,
    Speed,
    StepRef,
    W1Matrix,
    W2Triple,
    WeightItem,
    adaptation_refusal,
    informed_refusal,
    pruned_refusal,
)


class ServingOp(Strict):
    """From the server itself once it serves, never from a client (no union below holds it): the
    loop's lateness window starts afresh, without the start-up's blocks."""

    op: Literal["serving"] = "serving"


class ModeRequest(Strict):
    mode: Literal[MODES]
    controller: Controller | None = Field(None, description="for track; default: the current one")
    reference: Reference | None = Field(None, description="for track; default: the current one")


class ParamsOp(ParamsPatch):
    op: Literal["params"]


class ModeOp(ModeRequest):
    op: Literal["mode"]


class StopOp(Strict):
    op: Literal["stop"]


class HomeOp(Strict):
    op: Literal["home"]


class PreslidingOp(Strict):
    """The presliding test on the rig as it is (``stribeck.core.experiments.presliding``); its bristles
    go into lugre's gains."""

    op: Literal["presliding"]


class ApplyTrainingOp(Strict):
    op: Literal["apply_training"]


class AckTripOp(Strict):
    """Acknowledge a trip: its banner goes; the rig stays idle."""

    op: Literal["ack_trip"]


class ResetAdaptationOp(Strict):
    """nfl_adaptive's weights back to the network's W2, its covariance to P0*I."""

    op: Literal["reset_adaptation"]


class LoadParamsetOp(Strict):
    op: Literal["load_paramset"]
    name: str = Field(pattern=r"^[A-Za-z0-9_-]{1,64}$")


I_MAX_A = NOMINAL_RIG.i_max_A


class CurveDoc(Strict):
    """the static friction curve the compensation's network was trained on"""

    F_S_A: float = Field(ge=0.0, le=I_MAX_A, description="[A]")
    F_C_A: float = Field(ge=0.0, le=I_MAX_A, description="[A]")
    omega_s_rps: float = Field(gt=0.0, le=100.0, description="[rps]")
    F_v_A_per_rps: float = Field(ge=0.0, le=1.0, description="[A/rps]")


class InformedDoc(Strict):
    """``nfl_informed``'s settings, as ``POST /api/diagnoses/{id}/compensate`` makes them from a
    diagnosis (``stribeck.core.experiments.informed.Informed.to_json``)."""

    J_hat_A_per_rps2: float = Field(gt=0.0, le=1.0, description="the NFL's inertia estimate [A per rps/s]")
    curve: CurveDoc
    offset_A: float = Field(0.0, ge=-I_MAX_A, le=I_MAX_A, description="a constant current fed forward [A]")
    feed_forward: dict[Literal[FEED_FORWARD], dict[Annotated[str, Field(max_length=40)], float | int | str]] = Field(
        default_factory=dict, description="found effect -> its fitted parameters"
    )
    ignored: Annotated[list[Annotated[str, Field(max_length=40)]], Field(max_length=16)] = Field(default_factory=list)
    W1: W1Matrix
    W2: W2Triple
    mask: MaskMatrix


class SetInformedOp(Strict):
    """Give ``nfl_informed`` its compensation (the API's compensate does this, then tracks)."""

    op: Literal["set_informed"]
    informed: InformedDoc


def compensation_commands(informed) -> tuple[SetInformedOp, ModeOp]:
    """The one click from a diagnosis to the controller: give nfl_informed ``informed`` (a
    ``stribeck.core.experiments.informed.Informed``), then Track with it. ValidationError if it does not fit."""
    doc = InformedDoc.model_validate(informed.to_json())
    return SetInformedOp(op="set_informed", informed=doc), ModeOp(op="mode", mode="track", controller="nfl_informed")


Command = Annotated[
    ParamsOp
    | ModeOp
    | StopOp
    | HomeOp
    | PreslidingOp
    | AckTripOp
    | ApplyTrainingOp
    | LoadParamsetOp
    | ArmCaptureOp
    | CancelCaptureOp
    | ResetAdaptationOp
    | SetInformedOp,
    Field(discriminator="op"),
]


class DiagnosisRequest(Strict):
    recording: str = Field(max_length=160, description="a .mcap or .csv file of the recordings folder")


class WsMessage(Strict):
    """A client's websocket message: {"type": "command", "id": ..., "body": {"op": ...}}."""

    type: Literal["command"]
    id: Annotated[str, Field(max_length=128)] | Annotated[int, Field(ge=-(2**53), le=2**53)]
    body: Command


__all__ = [  # what the command path imports from here, the models of the submodules among them
    "I_MAX_A",
    "MAX_PENDING_COMMANDS",
    "U_REF_LIMIT_A",
    "W1_LIMIT",
    "W2_LIMIT",
    "AckTripOp",
    "AdaptationPatch",
    "ApplyTrainingOp",
    "ArmCaptureOp",
    "CancelCaptureOp",
    "CaptureRequest",
    "Command",
    "CommandError",
    "ConstantRef",
    "Controller",
    "CurveDoc",
    "CycleTrigger",
    "DiagnosisRequest",
    "EffectName",
    "EffectParams",
    "GainsPatch",
    "HomeOp",
    "ImmediateTrigger",
    "InformedDoc",
    "LevelTrigger",
    "LimitsPatch",
    "LoadParamsetOp",
    "LoopBusyError",
    "LuGreGainsPatch",
    "MaskMatrix",
    "ModeOp",
    "ModeRequest",
    "ModeTrigger",
    "NFLAdaptiveGainsPatch",
    "NFLGainsPatch",
    "NetworkPatch",
    "PIDGainsPatch",
    "PIGainsPatch",
    "PaperRef",
    "ParamsOp",
    "ParamsPatch",
    "PreslidingOp",
    "Reference",
    "ResetAdaptationOp",
    "RigPatch",
    "ServingOp",
    "SetInformedOp",
    "SignalName",
    "SineRef",
    "Speed",
    "StepRef",
    "StopOp",
    "Strict",
    "Trigger",
    "W1Matrix",
    "W2Triple",
    "WeightItem",
    "WsMessage",
    "adaptation_refusal",
    "compensation_commands",
    "informed_refusal",
    "pruned_refusal",
]
