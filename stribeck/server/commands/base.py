"""What every command model shares (strict validation: no extra fields, no coercion, finite
numbers), and the refusal of a well-formed command."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict

from stribeck.core.errors import StribeckError


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)


class CommandError(StribeckError):
    """A well-formed command that cannot be carried out now (e.g. train before identify)."""
