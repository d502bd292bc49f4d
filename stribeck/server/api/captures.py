"""TRACE captures: arm one, list them, cancel one. The engine runs on the loop; its list of
captures comes with the state."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException

from stribeck.server import commands as cm
from stribeck.server.api.deps import AUTH, Ctx

router = APIRouter()


@router.post("/api/captures", dependencies=AUTH, summary="Arm a TRACE capture; returns its id")
async def arm_capture(ctx: Ctx, req: cm.CaptureRequest) -> dict:
    return await ctx.run(req)


@router.get("/api/captures", summary="Armed, running and recent captures with their state")
async def list_captures(ctx: Ctx) -> list[dict]:
    return ctx.loop_state().captures


@router.get("/api/captures/{cid}")
async def get_capture(ctx: Ctx, cid: int) -> dict:
    for c in ctx.loop_state().captures:
        if c["id"] == cid:
            return c
    raise HTTPException(404, f"no capture {cid}")


@router.delete("/api/captures/{cid}", dependencies=AUTH, summary="Cancel a capture (a file being written is closed)")
async def cancel_capture(ctx: Ctx, cid: int) -> dict:
    return await ctx.run(cm.CancelCaptureOp(op="cancel_capture", id=cid))
