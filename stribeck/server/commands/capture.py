"""A TRACE capture's request: which signals, how long, from which trigger."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from stribeck.core.names import CAPTURE_SIGNALS, MODES
from stribeck.server.commands.base import Strict

SignalName = Literal[CAPTURE_SIGNALS]


class ImmediateTrigger(Strict):
    kind: Literal["immediate"]


class LevelTrigger(Strict):
    kind: Literal["level"]
    signal: SignalName
    level: float = Field(ge=-1e6, le=1e6, description="in the signal's unit")
    edge: Literal["rising", "falling", "either"] = "rising"


class ModeTrigger(Strict):
    kind: Literal["mode"]
    to: Literal[MODES]


class CycleTrigger(Strict):
    kind: Literal["cycle"]
    """the start of the next tracking cycle"""


Trigger = Annotated[ImmediateTrigger | LevelTrigger | ModeTrigger | CycleTrigger, Field(discriminator="kind")]


class CaptureRequest(Strict):
    """A TRACE capture. The file holds ``length_s`` of samples, of which the first
    ``pretrigger_s`` come before the trigger instant."""

    signals: Annotated[list[SignalName], Field(min_length=1, max_length=len(CAPTURE_SIGNALS))] = Field(
        default_factory=lambda: ["u", "omega", "omega_ref", "theta", "x", "i", "friction_hat"]
    )
    decimation: int = Field(1, ge=1, le=10000, description="1 = every 1e-4 s sample; n = the mean of each n samples")
    length_s: float = Field(10.0, gt=0.0, le=3600.0, description="[s] of samples in each file")
    pretrigger_s: float = Field(0.0, ge=0.0, le=10.0, description="[s] before the trigger, within length_s")
    trigger: Trigger = Field(default_factory=lambda: ImmediateTrigger(kind="immediate"))
    repeat: int = Field(1, ge=1, le=1000, description="captures in a row, one file each")
    label: str = Field("", pattern=r"^[A-Za-z0-9_-]{0,64}$")

    @model_validator(mode="after")
    def _consistent(self):
        if self.pretrigger_s > self.length_s:
            raise ValueError("pretrigger_s must not exceed length_s")
        if len(set(self.signals)) != len(self.signals):
            raise ValueError("signals must not repeat")
        if self.length_s / 1e-4 / self.decimation < 1:
            raise ValueError("length_s holds no sample at this decimation")
        return self


class ArmCaptureOp(CaptureRequest):
    op: Literal["capture"]


class CancelCaptureOp(Strict):
    op: Literal["cancel_capture"]
    id: int = Field(ge=1)
