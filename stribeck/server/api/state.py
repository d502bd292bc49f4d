"""The loop's state and live settings, and the commands that steer it: mode, stop, home, the
presliding test, the trip's acknowledge, training and identification results."""

from __future__ import annotations

import asyncio

from fastapi import APIRouter, HTTPException, Query

from stribeck.core.errors import ParameterError
from stribeck.server import commands as cm
from stribeck.server.api.deps import AUTH, Ctx, ServerContext
from stribeck.server.lateness import LATENESS_RING
from stribeck.server.live import adaptation_after, adaptation_from_doc
from stribeck.server.state import LoopState

router = APIRouter()


def refuse_uncompensated(ctx: ServerContext, controller: str | None) -> None:
    """422 for nfl_informed before it has a compensation (the loop refuses it too: a race, 409)."""
    why = cm.informed_refusal(controller, ctx.loop_state().informed is not None)
    if why:
        raise HTTPException(422, why)


def refuse_patch(ctx: ServerContext, patch: cm.ParamsPatch) -> None:
    """422 for a patch the loop would refuse as it stands (it refuses it too: a race with another
    client's change, 409)."""
    controller = patch.controller or ctx.params().get("controller")
    why = cm.adaptation_refusal(patch.adaptation, controller)
    if why:
        raise HTTPException(422, why)
    current = ctx.params().get("adaptation")
    if patch.adaptation is not None and current is not None:
        try:  # bounds out of order with the other bound as it is
            adaptation_after(adaptation_from_doc(current), patch.adaptation)
        except ParameterError as exc:
            raise HTTPException(422, str(exc)) from None
    refuse_uncompensated(ctx, patch.controller)
    mask = ctx.params().get("network", {}).get("mask")
    why = cm.pruned_refusal(patch.network, mask) if mask is not None else None
    if why:
        raise HTTPException(422, why)


@router.get(
    "/api/state",
    response_model=LoopState,
    summary="Mode, time, loop figures, latest signals, tracking RMS, trip, error",
    responses={503: {"description": "the loop has not published its state yet"}},
)
async def get_state(ctx: Ctx) -> LoopState:
    return ctx.state()


@router.get("/api/loop/lateness", summary="Lateness percentiles over each of the last N blocks (benchmarks)")
async def get_lateness(ctx: Ctx, blocks: int = Query(2000, ge=1, le=LATENESS_RING)) -> dict:
    return await asyncio.to_thread(ctx.hub.lateness, blocks)


@router.get("/api/params", summary="The live settings (controller, gains, network, reference, speed, limits)")
async def get_params(ctx: Ctx) -> dict:
    return ctx.params()


@router.patch("/api/params", dependencies=AUTH, summary="Partial update; a value that fails validation changes nothing")
async def patch_params(ctx: Ctx, patch: cm.ParamsPatch) -> dict:
    refuse_patch(ctx, patch)
    return await ctx.run(patch)


@router.post(
    "/api/adaptation/reset",
    dependencies=AUTH,
    summary="nfl_adaptive's output weights back to the network's W2 (422 with another controller)",
)
async def reset_adaptation(ctx: Ctx) -> dict:
    controller = ctx.params().get("controller")
    if controller != "nfl_adaptive":
        raise HTTPException(422, f"adaptation runs in the controller nfl_adaptive, not {controller}")
    return await ctx.run(cm.ResetAdaptationOp(op="reset_adaptation"))


@router.post("/api/mode", dependencies=AUTH, summary="idle, identify, train or track")
async def post_mode(ctx: Ctx, req: cm.ModeRequest) -> dict:
    refuse_uncompensated(ctx, req.controller)
    return await ctx.run(req)


@router.post("/api/stop", dependencies=AUTH, summary="Current to zero at once; mode idle")
async def post_stop(ctx: Ctx) -> dict:
    return await ctx.run(cm.StopOp(op="stop"))


@router.post("/api/home", dependencies=AUTH, summary="Drive the carriage slowly back to x = 0")
async def post_home(ctx: Ctx) -> dict:
    return await ctx.run(cm.HomeOp(op="home"))


@router.post(
    "/api/lugre/presliding",
    dependencies=AUTH,
    summary="The presliding test (a 0.5 s current sine below breakaway, open loop): lugre's bristles from it",
)
async def post_presliding(ctx: Ctx) -> dict:
    return await ctx.run(cm.PreslidingOp(op="presliding"))


@router.post("/api/trip/ack", dependencies=AUTH, summary="Acknowledge the trip shown in the state (409 if none)")
async def ack_trip(ctx: Ctx) -> dict:
    return await ctx.run(cm.AckTripOp(op="ack_trip"))


@router.post("/api/training/apply", dependencies=AUTH, summary="Use the trained weights in the NFL network")
async def apply_training(ctx: Ctx) -> dict:
    return await ctx.run(cm.ApplyTrainingOp(op="apply_training"))


@router.get("/api/identification", summary="The last identification: velocity-current pairs and stiction points")
async def get_identification(ctx: Ctx) -> dict:
    ident = ctx.hub.artifact("identification")
    if ident is None:
        raise HTTPException(404, 'no identification yet: POST /api/mode {"mode": "identify"}')
    return ident.to_json()


@router.get("/api/training", summary="The last training: weights, SSE per epoch")
async def get_training(ctx: Ctx) -> dict:
    tr = ctx.hub.artifact("training")
    if tr is None:
        raise HTTPException(404, "no training yet")
    return tr.to_json()
