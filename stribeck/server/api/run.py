"""A client's command (websocket or Foxglove) to the loop: a stored set's name becomes its
patch, and every refusal is one line (:class:`RefusedError`)."""

from __future__ import annotations

from fastapi import HTTPException
from pydantic import ValidationError

from stribeck.core.errors import StribeckError
from stribeck.server import commands as cm
from stribeck.server.api.deps import ServerContext, short_error
from stribeck.server.api.paramsets import stored_set


class RefusedError(Exception):
    """Why a command was not applied, in one line."""


async def run_command(ctx: ServerContext, body, source: str) -> dict:
    """Apply ``body`` (a command model) as ``source``: the loop's answer, or :class:`RefusedError`."""
    try:
        if isinstance(body, cm.LoadParamsetOp):
            body = cm.ParamsPatch.model_validate(stored_set(ctx.sets, body.name))
        return await ctx.run(body, source=source)
    except HTTPException as exc:
        raise RefusedError(str(exc.detail)) from None
    except (StribeckError, ValidationError) as exc:
        raise RefusedError(short_error(exc)) from None
