"""What every command model shares (strict validation: no extra fields, no coercion, finite
numbers), and the refusal of a well-formed command."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict

from stribeck.core.errors import StribeckError


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)


class CommandError(StribeckError):
    """A well-formed command that cannot be carried out now (e.g. train before identify)."""


MAX_PENDING_COMMANDS = 256
"""commands handed to the loop and not yet applied; one more is refused (a stop never is)"""


class LoopBusyError(CommandError):
    """MAX_PENDING_COMMANDS wait for the loop already: try again in a moment."""

    def __init__(self) -> None:
        super().__init__(f"{MAX_PENDING_COMMANDS} commands wait for the loop already; try again in a moment")
