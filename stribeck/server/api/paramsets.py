"""Named parameter sets: list, read, save the live settings, delete, load into the loop, diff."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Query
from pydantic import ValidationError

from stribeck.core.errors import DataError
from stribeck.server import commands as cm
from stribeck.server.api.deps import AUTH, Ctx
from stribeck.server.services.paramsets import ParamSets, diff

router = APIRouter()


def stored_set(sets: ParamSets, name: str) -> dict:
    """The set ``name``, or 404 (none) / 422 (a bad name, a file that does not validate)."""
    try:
        return sets.get(name)
    except KeyError:
        raise HTTPException(404, f"no parameter set {name!r}") from None
    except (DataError, ValidationError) as exc:
        raise HTTPException(422, str(exc)) from None


@router.get("/api/paramsets", summary="Names of the saved and built-in parameter sets")
async def list_sets(ctx: Ctx) -> list[dict]:
    return ctx.sets.list()


@router.get("/api/paramsets/{name}")
async def get_set(ctx: Ctx, name: str) -> dict:
    return stored_set(ctx.sets, name)


@router.put("/api/paramsets/{name}", dependencies=AUTH, summary="Save the live settings under this name")
async def save_set(ctx: Ctx, name: str) -> dict:
    try:
        ctx.sets.save(name, ctx.params())
    except (DataError, ValidationError) as exc:
        raise HTTPException(422, str(exc)) from None
    return {"saved": name}


@router.delete("/api/paramsets/{name}", dependencies=AUTH)
async def delete_set(ctx: Ctx, name: str) -> dict:
    try:
        ctx.sets.delete(name)
    except KeyError:
        raise HTTPException(404, f"no parameter set {name!r}") from None
    except DataError as exc:
        raise HTTPException(422, str(exc)) from None
    return {"deleted": name}


@router.post("/api/paramsets/{name}/load", dependencies=AUTH, summary="Apply a parameter set to the live settings")
async def load_set(ctx: Ctx, name: str) -> dict:
    return await ctx.run(cm.ParamsPatch.model_validate(stored_set(ctx.sets, name)))


@router.get("/api/paramsets/{name}/diff", summary="Fields where a set differs from the live settings or another set")
async def diff_set(ctx: Ctx, name: str, against: str = Query("current")) -> list[dict]:
    base = ctx.params() if against == "current" else stored_set(ctx.sets, against)
    return diff(base, stored_set(ctx.sets, name))
