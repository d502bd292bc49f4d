"""Diagnosis jobs: submit a recording (by name, or uploaded), watch the job, fetch its report's
figures, compensate in the controller from a finished one, cancel or remove one."""

from __future__ import annotations

import asyncio

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import FileResponse
from pydantic import ValidationError
from starlette.datastructures import UploadFile as StarletteUpload

from stribeck.core.errors import StribeckError
from stribeck.core.experiments.informed import informed_from_diagnosis
from stribeck.core.recording.store import DIAGNOSABLE_NAME
from stribeck.server import commands as cm
from stribeck.server.api.deps import AUTH, Ctx, ServerContext, short_error
from stribeck.server.api.recordings import save_upload
from stribeck.server.services.diagnoses import QueueFullError

router = APIRouter()

SUBMIT_BODY = {
    "requestBody": {
        "content": {
            "application/json": {"schema": cm.DiagnosisRequest.model_json_schema()},
            "multipart/form-data": {
                "schema": {"type": "object", "properties": {"file": {"type": "string", "format": "binary"}}}
            },
        }
    }
}
"""the two bodies POST /api/diagnoses takes, for the OpenAPI document (the route reads the body itself)"""


def job_or_404(ctx: ServerContext, job_id: int) -> dict:
    job = ctx.diagnoses.get(job_id)
    if job is None:
        raise HTTPException(404, f"no diagnosis {job_id}")
    return job


async def recording_of(ctx: ServerContext, request: Request) -> str:
    """The recording a submission names, or the one it uploads (kept in the folder)."""
    if request.headers.get("content-type", "").startswith("multipart/form-data"):
        async with request.form() as form:  # closes the spooled file it parsed into
            file = form.get("file")
            if not isinstance(file, StarletteUpload):
                raise HTTPException(422, "a multipart upload needs its file in the field 'file'")
            return await save_upload(ctx, file)
    try:
        return cm.DiagnosisRequest.model_validate_json(await request.body()).recording
    except ValidationError as exc:
        raise HTTPException(422, short_error(exc)) from None


@router.post(
    "/api/diagnoses",
    dependencies=AUTH,
    status_code=202,
    summary="Diagnose a recording: JSON {'recording': NAME} of the recordings folder, or a multipart upload "
    "(field 'file', CSV, MCAP, MF4 or MAT, kept in the folder); returns the job (429 if 4 wait)",
    openapi_extra=SUBMIT_BODY,
)
async def post_diagnosis(ctx: Ctx, request: Request) -> dict:
    name = await recording_of(ctx, request)
    path = ctx.recording_path(name, DIAGNOSABLE_NAME)
    try:
        return ctx.diagnoses.submit(path)
    except QueueFullError as exc:
        raise HTTPException(429, str(exc)) from None


@router.get("/api/diagnoses/{job_id}", summary="A diagnosis job: state, progress, step and, when done, the result")
async def get_diagnosis(ctx: Ctx, job_id: int) -> dict:
    return job_or_404(ctx, job_id)


@router.get("/api/diagnoses/{job_id}/report/{file}", summary="A file of a finished diagnosis's report (its figures)")
async def get_diagnosis_report(ctx: Ctx, job_id: int, file: str):
    job_or_404(ctx, job_id)
    path = ctx.diagnoses.report_file(job_id, file)
    if path is None:
        raise HTTPException(404, f"no report file {file!r} for diagnosis {job_id}")
    return FileResponse(path)


@router.post(
    "/api/diagnoses/{job_id}/compensate",
    dependencies=AUTH,
    summary="nfl_informed from a finished diagnosis (the network re-trained on the recorded rig, J_hat, the "
    "feed-forward of what it found), then track with it",
)
async def compensate(ctx: Ctx, job_id: int) -> dict:
    job = job_or_404(ctx, job_id)
    if job["state"] != "done":
        raise HTTPException(409, f"diagnosis {job_id} is {job['state']}: compensate from a finished one")
    try:
        informed = await asyncio.to_thread(informed_from_diagnosis, job["result"])
        give, track = cm.compensation_commands(informed)
    except (StribeckError, ValidationError) as exc:
        raise HTTPException(422, f"no compensation from diagnosis {job_id}: {exc}") from None
    applied = await ctx.run(give)
    try:
        tracked = await ctx.run(track)
    except HTTPException as exc:  # an unsafe start, say: the compensation is in, the Track is not
        if exc.status_code != 409:
            raise
        raise HTTPException(409, f"nfl_informed has the compensation; not tracking: {exc.detail}") from None
    return {
        "informed": informed.to_json(),
        "not_compensated": informed.not_compensated(),
        "set": applied,
        "track": tracked,
    }


@router.delete(
    "/api/diagnoses/{job_id}", dependencies=AUTH, summary="Cancel a queued or running job; remove a finished one"
)
async def delete_diagnosis(ctx: Ctx, job_id: int) -> dict:
    job = ctx.diagnoses.cancel(job_id)
    if job is None:
        raise HTTPException(404, f"no diagnosis {job_id}")
    return job
