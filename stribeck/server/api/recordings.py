"""The recordings folder: list, download (MCAP, or the interchange CSV), upload, delete."""

from __future__ import annotations

import asyncio

from fastapi import APIRouter, HTTPException, Query, UploadFile
from fastapi.responses import FileResponse, Response

from stribeck.core.errors import DataError
from stribeck.core.names import EXPORT_FORMATS
from stribeck.core.recording.export import MEDIA_TYPES
from stribeck.core.recording.mcap_read import info as recording_info
from stribeck.server.api.deps import AUTH, Ctx, ServerContext

router = APIRouter()

RECORDING_FIELDS = ("name", "size_bytes", "duration_s", "samples", "created", "label", "topics", "recovered", "partial")
"""what GET /api/recordings lists of each file (partial: cut short, kept readable)"""


async def save_upload(ctx: ServerContext, file: UploadFile) -> str:
    """Keep an uploaded recording in the folder; its name, or 422 (nothing kept)."""
    data = await file.read()
    try:
        return await asyncio.to_thread(ctx.store.save_upload, file.filename or "", data)
    except (ValueError, DataError) as exc:  # foreign, truncated, empty, a bad name
        raise HTTPException(422, str(exc)) from None


@router.get("/api/recordings", summary="Name, size, duration, samples, created, label, topics of each recording")
async def list_recordings(ctx: Ctx) -> list[dict]:
    out = []
    for p in (ctx.cfg.recordings / n for n in ctx.store.names()):
        try:
            i = recording_info(p)
        except DataError as exc:
            out.append({"name": p.name, "size_bytes": p.stat().st_size, "error": str(exc)})
            continue
        out.append({k: i[k] for k in RECORDING_FIELDS})
    return out


@router.get(
    "/api/recordings/{name}",
    summary="Download a recording (MCAP), or ?format=csv|mf4|mat for the interchange CSV, ASAM MDF 4 or MATLAB .mat",
)
async def get_recording(
    ctx: Ctx, name: str, format: str = Query("mcap", pattern=f"^(mcap|{'|'.join(EXPORT_FORMATS)})$")
):
    path = ctx.recording_path(name)
    if format == "mcap":
        return FileResponse(path, media_type="application/octet-stream", filename=name)
    try:
        data = await asyncio.to_thread(ctx.store.export, name, format)
    except DataError as exc:
        raise HTTPException(422, str(exc)) from None
    return Response(
        data,
        media_type=MEDIA_TYPES[format],
        headers={"Content-Disposition": f'attachment; filename="{name[:-5]}.{format}"'},
    )


@router.post(
    "/api/recordings",
    dependencies=AUTH,
    status_code=201,
    summary="Upload a recording: multipart field 'file', an interchange CSV or an MCAP, at most 50 MiB",
)
async def upload_recording(ctx: Ctx, file: UploadFile) -> dict:
    name = await save_upload(ctx, file)
    return {"name": name, "size_bytes": (ctx.cfg.recordings / name).stat().st_size}


@router.delete("/api/recordings/{name}", dependencies=AUTH)
async def delete_recording(ctx: Ctx, name: str) -> dict:
    ctx.recording_path(name)
    ctx.store.delete(name)
    return {"deleted": name}
