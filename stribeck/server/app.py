"""The FastAPI application: REST under /api, frames and commands on /ws, docs at /docs.

Handlers never touch the simulation: they validate (pydantic, :mod:`stribeck.server.commands`), put
the command on the loop thread's queue and await its answer. The lifespan owns the loop
thread. All websocket tasks run on the event loop thread, as does the envelope cache.
"""

from __future__ import annotations

import asyncio
import concurrent.futures as cf
import contextlib
import hmac
import json
import logging
import math
import threading
from collections.abc import Callable
from contextlib import asynccontextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from fastapi import Depends, FastAPI, HTTPException, Query, Request, UploadFile, WebSocket
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, PlainTextResponse
from fastapi_offline import FastAPIOffline
from pydantic import ValidationError
from starlette.datastructures import UploadFile as StarletteUpload
from starlette.websockets import WebSocketDisconnect

from stribeck.core.errors import DataError, ParameterError, StribeckError
from stribeck.core.experiments.informed import informed_from_diagnosis
from stribeck.core.recording.mcap_io import info as recording_info
from stribeck.core.recording.store import DIAGNOSABLE_NAME, UPLOAD_MAX_BYTES, NotFoundError, Store
from stribeck.server import commands as cm
from stribeck.server import procstat
from stribeck.server.capture import recover_partials
from stribeck.server.diagnoses import Diagnoses, QueueFullError
from stribeck.server.frames import FRAME_SIGNALS, EnvelopeCache, frame_signals, frame_state
from stribeck.server.hub import LATENESS_RING, Hub
from stribeck.server.live import LiveSettings, adaptation_after, adaptation_from_doc
from stribeck.server.loop_process import LoopProcess
from stribeck.server.loop_thread import CommandError, LoopThread
from stribeck.server.paramsets import ParamSets, diff

log = logging.getLogger("stribeck.api")

MAX_BODY_BYTES = 64 * 1024
MAX_WS_MESSAGE_BYTES = 64 * 1024
MAX_FRAME_BLOCKS = 256
"""the newest blocks one frame covers at most (1.3 s at x1; a frame at 30 Hz holds about 7): a
client whose frames fell behind (a starved event loop) skips to the newest, counted in
``lost_blocks``, instead of merging thousands of blocks per frame and falling further behind"""
CLIENT_QUEUE_FRAMES = 8
SEND_TIMEOUT_S = 10.0
LOOPBACK = {"127.0.0.1", "localhost", "::1"}
RECORDING_FIELDS = ("name", "size_bytes", "duration_s", "samples", "created", "label", "topics", "recovered", "partial")
"""what GET /api/recordings lists of each file (partial: cut short, kept readable)"""


@dataclass
class ServeConfig:
    host: str = "127.0.0.1"
    port: int = 8000
    token: str | None = None
    speed: str = "1"
    recordings: Path = Path("recordings")
    paramsets: Path = Path("paramsets")
    panel_port: int | None = None
    """the viser panel's port; None = no panel"""
    panel: Callable[..., Any] | None = None
    """builds the panel: ``panel(lt, hub, cfg)`` -> an object with ``stop()``; handed in by the
    entry point (``stribeck.cli``), so the server never imports the page"""
    loop: str = "process"
    """where the loop runs: "process" (a child process: its own interpreter lock) or "thread"
    (in this process: tests that reach into the loop)"""
    max_clients: int = 64
    max_browsers: int = 8
    """panel browsers at once; one more is refused with a notice (see stribeck/web/browsers.py)"""
    """websocket clients at once; one more is closed with code 1013 (try again later)"""
    allowed_origins: tuple[str, ...] = ()
    """extra origins (scheme://host:port) allowed on the websocket, beyond loopback and host"""


@dataclass
class ClientStats:
    id: int
    rate_hz: float
    can_command: bool
    frames_sent: int = 0
    frames_dropped: int = 0
    blocks_lost: int = 0
    extra: dict = field(default_factory=dict)


UPLOAD_BODY_BYTES = UPLOAD_MAX_BYTES + 64 * 1024
"""an upload's body: the file and its multipart framing"""
BODY_LIMITS = {("POST", "/api/recordings"): UPLOAD_BODY_BYTES, ("POST", "/api/diagnoses"): UPLOAD_BODY_BYTES}
"""request bodies allowed beyond MAX_BODY_BYTES, by (method, path)"""


class BodyLimit:
    """ASGI middleware: refuse request bodies over their limit (``limit``, or BODY_LIMITS for
    an upload) with 413, as soon as it is declared or streamed past it."""

    def __init__(self, app, limit: int = MAX_BODY_BYTES) -> None:
        self.app, self.default = app, limit

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        limit = BODY_LIMITS.get((scope.get("method"), scope.get("path")), self.default)
        declared = dict(scope.get("headers") or []).get(b"content-length")
        if declared is not None and (not declared.isdigit() or int(declared) > limit):
            return await JSONResponse({"detail": f"request body over {limit} bytes"}, 413)(scope, receive, send)
        seen = 0

        async def limited():
            nonlocal seen
            msg = await receive()
            seen += len(msg.get("body", b""))
            if seen > limit:
                raise HTTPException(413, f"request body over {limit} bytes")
            return msg

        return await self.app(scope, limited, send)


TRIM_EVERY_S = 30.0
"""how often the server hands its heap's free pages back to the kernel [s]"""


async def _trim_heap_every(period_s: float) -> None:
    while await asyncio.sleep(period_s, True):
        await asyncio.to_thread(procstat.trim_heap)


IO_THREADS = 2
"""threads of the event loop's executor (a CSV download, an upload, the heap's trim, a lateness
window), all started with the server"""


def started_pool(n: int, name: str) -> cf.ThreadPoolExecutor:
    """A pool of ``n`` threads, every one started now. A pool started on demand adds a thread
    whenever all of its threads are busy, and its threads never end: under load the server's
    thread count grew by one an hour into a soak. This one's count is fixed from the start."""
    pool = cf.ThreadPoolExecutor(n, thread_name_prefix=name)
    barrier = threading.Barrier(n)
    for f in [pool.submit(barrier.wait, 10.0) for _ in range(n)]:
        f.result()
    return pool


def create_app(cfg: ServeConfig) -> FastAPI:
    @asynccontextmanager
    async def lifespan(app: FastAPI):
        hub = Hub()
        asyncio.get_running_loop().set_default_executor(started_pool(IO_THREADS, "server-io"))
        cfg.recordings.mkdir(parents=True, exist_ok=True)
        app.state.recovered = recover_partials(cfg.recordings)  # captures cut short by a crash
        if cfg.loop == "process":
            lt = LoopProcess(hub, LiveSettings(speed=cfg.speed), recordings=cfg.recordings)
        else:
            lt = LoopThread(hub, LiveSettings(speed=cfg.speed), recordings=cfg.recordings)
            lt.capture.writer.ensure_started()  # here, not at the first capture: spawning stalls its caller
        lt.start()
        while hub.seq == 0 and lt.is_alive():  # the first block (loads the compiled loop) is in
            await asyncio.sleep(0.01)
        if not lt.is_alive():
            raise RuntimeError("the loop did not start: see the log above")
        app.state.hub, app.state.loop, app.state.clients = hub, lt, {}
        app.state.panel = None
        app.state.diagnoses = Diagnoses()
        if cfg.panel_port is not None and cfg.panel is not None:
            app.state.panel = cfg.panel(lt, hub, cfg, app.state.diagnoses)
        with contextlib.suppress(CommandError, TimeoutError):  # the lateness from here on, not the start's
            await asyncio.wait_for(asyncio.wrap_future(lt.submit(cm.ServingOp(), "server")), 10.0)
        procstat.freeze_heap()  # the server's own full collections would delay frames and pages
        trimmer = asyncio.create_task(_trim_heap_every(TRIM_EVERY_S))
        try:
            yield
        finally:
            trimmer.cancel()
            if app.state.panel is not None:
                app.state.panel.stop()
            app.state.diagnoses.shutdown()
            lt.shutdown()

    # the docs' scripts and styles come from the fastapi-offline package, not a CDN: lab PCs are often offline
    app = FastAPIOffline(
        title="stribeck",
        summary="Real-time simulated robot drive: live gains, identification, training, tracking.",
        lifespan=lifespan,
    )
    app.add_middleware(BodyLimit)

    @app.exception_handler(RequestValidationError)
    async def invalid(request: Request, exc: RequestValidationError) -> JSONResponse:
        # FastAPI's own handler echoes the input, which fails on NaN; say what and where only
        errors = [{"loc": list(e.get("loc", ())), "msg": e.get("msg"), "type": e.get("type")} for e in exc.errors()]
        return JSONResponse({"detail": errors}, status_code=422)

    sets = ParamSets(cfg.paramsets)
    cache = EnvelopeCache()

    def authorized(header: str | None) -> bool:
        if not cfg.token:
            return True
        return header is not None and hmac.compare_digest(header.encode(), f"Bearer {cfg.token}".encode())

    async def require_token(request: Request) -> None:  # async: a plain def would run on a pool thread
        if not authorized(request.headers.get("authorization")):
            raise HTTPException(401, "this server needs a token for commands: Authorization: Bearer <token>")

    async def run(request: Request | None, command, lt: LoopThread | None = None, source: str = "rest") -> dict:
        lt = lt or request.app.state.loop
        try:
            applied = await asyncio.wait_for(asyncio.wrap_future(lt.submit(command, source)), 10.0)
        except CommandError as exc:
            raise HTTPException(409, str(exc)) from None
        except TimeoutError:
            raise HTTPException(503, "the loop did not answer in 10 s") from None
        return {"applied_at_s": applied.applied_at_s, **applied.detail}

    def state_with_clients(app_: FastAPI) -> dict:
        st = dict(app_.state.hub.state())
        st["clients"] = [
            {"id": c.id, "rate_hz": c.rate_hz, "frames_sent": c.frames_sent, "frames_dropped": c.frames_dropped}
            for c in app_.state.clients.values()
        ]
        return st

    auth = [Depends(require_token)]

    @app.get("/api/state", summary="Mode, time, loop figures, latest signals, tracking RMS, trip, error")
    async def get_state(request: Request) -> dict:
        return state_with_clients(request.app)

    @app.get("/api/loop/lateness", summary="Lateness percentiles over each of the last N blocks (benchmarks)")
    async def get_lateness(request: Request, blocks: int = Query(2000, ge=1, le=LATENESS_RING)) -> dict:
        return await asyncio.to_thread(request.app.state.hub.lateness, blocks)

    @app.get("/api/params", summary="The live settings (controller, gains, network, reference, speed, limits)")
    async def get_params(request: Request) -> dict:
        return request.app.state.hub.state().get("params", {})

    def refuse_uncompensated(request: Request, controller: str | None) -> None:
        """422 for nfl_informed before it has a compensation (the loop refuses it too: a race, 409)."""
        why = cm.informed_refusal(controller, request.app.state.hub.state().get("informed") is not None)
        if why:
            raise HTTPException(422, why)

    @app.patch(
        "/api/params", dependencies=auth, summary="Partial update; a value that fails validation changes nothing"
    )
    async def patch_params(request: Request, patch: cm.ParamsPatch) -> dict:
        controller = patch.controller or request.app.state.hub.state().get("params", {}).get("controller")
        why = cm.adaptation_refusal(patch.adaptation, controller)
        if why:  # the loop refuses it too (a race with another client's change: 409)
            raise HTTPException(422, why)
        current = request.app.state.hub.state().get("params", {}).get("adaptation")
        if patch.adaptation is not None and current is not None:
            try:  # bounds out of order with the other bound as it is (the loop refuses it too)
                adaptation_after(adaptation_from_doc(current), patch.adaptation)
            except ParameterError as exc:
                raise HTTPException(422, str(exc)) from None
        refuse_uncompensated(request, patch.controller)
        mask = request.app.state.hub.state().get("params", {}).get("network", {}).get("mask")
        why = cm.pruned_refusal(patch.network, mask) if mask is not None else None
        if why:  # the loop refuses it too (a race with another client's mask change: 409)
            raise HTTPException(422, why)
        return await run(request, patch)

    @app.post(
        "/api/adaptation/reset",
        dependencies=auth,
        summary="nfl_adaptive's output weights back to the network's W2 (422 with another controller)",
    )
    async def reset_adaptation(request: Request) -> dict:
        controller = request.app.state.hub.state().get("params", {}).get("controller")
        if controller != "nfl_adaptive":
            raise HTTPException(422, f"adaptation runs in the controller nfl_adaptive, not {controller}")
        return await run(request, cm.ResetAdaptationOp(op="reset_adaptation"))

    @app.post("/api/mode", dependencies=auth, summary="idle, identify, train or track")
    async def post_mode(request: Request, req: cm.ModeRequest) -> dict:
        refuse_uncompensated(request, req.controller)
        return await run(request, req)

    @app.post("/api/stop", dependencies=auth, summary="Current to zero at once; mode idle")
    async def post_stop(request: Request) -> dict:
        return await run(request, cm.StopOp(op="stop"))

    @app.post("/api/home", dependencies=auth, summary="Drive the carriage slowly back to x = 0")
    async def post_home(request: Request) -> dict:
        return await run(request, cm.HomeOp(op="home"))

    @app.post(
        "/api/lugre/presliding",
        dependencies=auth,
        summary="The presliding test (a 0.5 s current sine below breakaway, open loop): lugre's bristles from it",
    )
    async def post_presliding(request: Request) -> dict:
        return await run(request, cm.PreslidingOp(op="presliding"))

    @app.post("/api/trip/ack", dependencies=auth, summary="Acknowledge the trip shown in the state (409 if none)")
    async def ack_trip(request: Request) -> dict:
        return await run(request, cm.AckTripOp(op="ack_trip"))

    @app.post("/api/training/apply", dependencies=auth, summary="Use the trained weights in the NFL network")
    async def apply_training(request: Request) -> dict:
        return await run(request, cm.ApplyTrainingOp(op="apply_training"))

    @app.get("/api/identification", summary="The last identification: velocity-current pairs and stiction points")
    async def get_identification(request: Request) -> dict:
        ident = request.app.state.hub.artifact("identification")
        if ident is None:
            raise HTTPException(404, 'no identification yet: POST /api/mode {"mode": "identify"}')
        return ident.to_json()

    @app.get("/api/training", summary="The last training: weights, SSE per epoch")
    async def get_training(request: Request) -> dict:
        tr = request.app.state.hub.artifact("training")
        if tr is None:
            raise HTTPException(404, "no training yet")
        return tr.to_json()

    # --- captures and recordings ----------------------------------------------------------
    @app.post("/api/captures", dependencies=auth, summary="Arm a TRACE capture; returns its id")
    async def arm_capture(request: Request, req: cm.CaptureRequest) -> dict:
        return await run(request, req)

    @app.get("/api/captures", summary="Armed, running and recent captures with their state")
    async def list_captures(request: Request) -> list[dict]:
        return request.app.state.hub.state().get("captures", [])

    @app.get("/api/captures/{cid}")
    async def get_capture(request: Request, cid: int) -> dict:
        for c in request.app.state.hub.state().get("captures", []):
            if c["id"] == cid:
                return c
        raise HTTPException(404, f"no capture {cid}")

    @app.delete("/api/captures/{cid}", dependencies=auth, summary="Cancel a capture (a file being written is closed)")
    async def cancel_capture(request: Request, cid: int) -> dict:
        return await run(request, cm.CancelCaptureOp(op="cancel_capture", id=cid))

    store = Store(cfg.recordings)

    def recording_path(name: str) -> Path:
        """The file ``name`` inside the recordings folder, or 404/400: no way out of it."""
        try:
            return store.path(name)
        except NotFoundError as exc:  # (a ValueError too: first)
            raise HTTPException(404, str(exc)) from None
        except ValueError as exc:
            raise HTTPException(400, str(exc)) from None

    @app.get("/api/recordings", summary="Name, size, duration, samples, created, label, topics of each recording")
    async def list_recordings() -> list[dict]:
        out = []
        for p in (cfg.recordings / n for n in store.names()):
            try:
                i = recording_info(p)
            except DataError as exc:
                out.append({"name": p.name, "size_bytes": p.stat().st_size, "error": str(exc)})
                continue
            out.append({k: i[k] for k in RECORDING_FIELDS})
        return out

    @app.get("/api/recordings/{name}", summary="Download a recording (MCAP), or ?format=csv for the interchange CSV")
    async def get_recording(name: str, format: str = Query("mcap", pattern="^(mcap|csv)$")):
        path = recording_path(name)
        if format == "mcap":
            return FileResponse(path, media_type="application/octet-stream", filename=name)
        try:
            data = await asyncio.to_thread(store.csv, name)
        except DataError as exc:
            raise HTTPException(422, str(exc)) from None
        return PlainTextResponse(
            data,
            media_type="text/csv",
            headers={"Content-Disposition": f'attachment; filename="{name[:-5]}.csv"'},
        )

    @app.post(
        "/api/recordings",
        dependencies=auth,
        status_code=201,
        summary="Upload a recording: multipart field 'file', an interchange CSV or an MCAP, at most 50 MiB",
    )
    async def upload_recording(file: UploadFile) -> dict:
        name = await _upload(file)
        return {"name": name, "size_bytes": (cfg.recordings / name).stat().st_size}

    @app.delete("/api/recordings/{name}", dependencies=auth)
    async def delete_recording(name: str) -> dict:
        recording_path(name)
        store.delete(name)
        return {"deleted": name}

    # --- diagnosis jobs ---------------------------------------------------------------------
    def _job(request: Request, job_id: int) -> dict:
        job = request.app.state.diagnoses.get(job_id)
        if job is None:
            raise HTTPException(404, f"no diagnosis {job_id}")
        return job

    async def _upload(file: UploadFile) -> str:
        """Keep an uploaded recording in the folder; its name, or 422 (nothing kept)."""
        data = await file.read()
        try:
            return await asyncio.to_thread(store.save_upload, file.filename or "", data)
        except (ValueError, DataError) as exc:  # foreign, truncated, empty, a bad name
            raise HTTPException(422, str(exc)) from None

    @app.post(
        "/api/diagnoses",
        dependencies=auth,
        status_code=202,
        summary="Diagnose a recording: JSON {'recording': NAME} of the recordings folder, or a multipart upload "
        "(field 'file', CSV or MCAP, kept in the folder); returns the job (429 if 4 wait)",
        openapi_extra={
            "requestBody": {
                "content": {
                    "application/json": {"schema": cm.DiagnosisRequest.model_json_schema()},
                    "multipart/form-data": {
                        "schema": {"type": "object", "properties": {"file": {"type": "string", "format": "binary"}}}
                    },
                }
            }
        },
    )
    async def post_diagnosis(request: Request) -> dict:
        if request.headers.get("content-type", "").startswith("multipart/form-data"):
            async with request.form() as form:  # closes the spooled file it parsed into
                file = form.get("file")
                if not isinstance(file, StarletteUpload):
                    raise HTTPException(422, "a multipart upload needs its file in the field 'file'")
                name = await _upload(file)
        else:
            try:
                name = cm.DiagnosisRequest.model_validate_json(await request.body()).recording
            except ValidationError as exc:
                raise HTTPException(422, _short(exc)) from None
        try:
            path = store.path(name, DIAGNOSABLE_NAME)
        except NotFoundError as exc:  # (a ValueError too: first)
            raise HTTPException(404, str(exc)) from None
        except ValueError as exc:
            raise HTTPException(400, str(exc)) from None
        try:
            return request.app.state.diagnoses.submit(path)
        except QueueFullError as exc:
            raise HTTPException(429, str(exc)) from None

    @app.get("/api/diagnoses/{job_id}", summary="A diagnosis job: state, progress, step and, when done, the result")
    async def get_diagnosis(request: Request, job_id: int) -> dict:
        return _job(request, job_id)

    @app.get("/api/diagnoses/{job_id}/report/{file}", summary="A file of a finished diagnosis's report (its figures)")
    async def get_diagnosis_report(request: Request, job_id: int, file: str):
        _job(request, job_id)
        path = request.app.state.diagnoses.report_file(job_id, file)
        if path is None:
            raise HTTPException(404, f"no report file {file!r} for diagnosis {job_id}")
        return FileResponse(path)

    @app.post(
        "/api/diagnoses/{job_id}/compensate",
        dependencies=auth,
        summary="nfl_informed from a finished diagnosis (the network re-trained on the recorded rig, J_hat, the "
        "feed-forward of what it found), then track with it",
    )
    async def compensate(request: Request, job_id: int) -> dict:
        job = _job(request, job_id)
        if job["state"] != "done":
            raise HTTPException(409, f"diagnosis {job_id} is {job['state']}: compensate from a finished one")
        try:
            informed = await asyncio.to_thread(informed_from_diagnosis, job["result"])
            give, track = cm.compensation_commands(informed)
        except (StribeckError, ValidationError) as exc:
            raise HTTPException(422, f"no compensation from diagnosis {job_id}: {exc}") from None
        applied = await run(request, give)
        try:
            tracked = await run(request, track)
        except HTTPException as exc:  # an unsafe start, say: the compensation is in, the Track is not
            if exc.status_code != 409:
                raise
            raise HTTPException(409, f"nfl_informed has the compensation; not tracking: {exc.detail}") from None
        return {"informed": informed.to_json(), "set": applied, "track": tracked}

    @app.delete(
        "/api/diagnoses/{job_id}", dependencies=auth, summary="Cancel a queued or running job; remove a finished one"
    )
    async def delete_diagnosis(request: Request, job_id: int) -> dict:
        job = request.app.state.diagnoses.cancel(job_id)
        if job is None:
            raise HTTPException(404, f"no diagnosis {job_id}")
        return job

    # --- parameter sets -------------------------------------------------------------------
    def _get_set(name: str) -> dict:
        try:
            return sets.get(name)
        except KeyError:
            raise HTTPException(404, f"no parameter set {name!r}") from None
        except (DataError, ValidationError) as exc:
            raise HTTPException(422, str(exc)) from None

    @app.get("/api/paramsets", summary="Names of the saved and built-in parameter sets")
    async def list_sets() -> list[dict]:
        return sets.list()

    @app.get("/api/paramsets/{name}")
    async def get_set(name: str) -> dict:
        return _get_set(name)

    @app.put("/api/paramsets/{name}", dependencies=auth, summary="Save the live settings under this name")
    async def save_set(request: Request, name: str) -> dict:
        try:
            sets.save(name, request.app.state.hub.state()["params"])
        except (DataError, ValidationError) as exc:
            raise HTTPException(422, str(exc)) from None
        return {"saved": name}

    @app.delete("/api/paramsets/{name}", dependencies=auth)
    async def delete_set(name: str) -> dict:
        try:
            sets.delete(name)
        except KeyError:
            raise HTTPException(404, f"no parameter set {name!r}") from None
        except DataError as exc:
            raise HTTPException(422, str(exc)) from None
        return {"deleted": name}

    @app.post("/api/paramsets/{name}/load", dependencies=auth, summary="Apply a parameter set to the live settings")
    async def load_set(request: Request, name: str) -> dict:
        return await run(request, cm.ParamsPatch.model_validate(_get_set(name)))

    @app.get("/api/paramsets/{name}/diff", summary="Fields where a set differs from the live settings or another set")
    async def diff_set(request: Request, name: str, against: str = Query("current")) -> list[dict]:
        base = request.app.state.hub.state()["params"] if against == "current" else _get_set(against)
        return diff(base, _get_set(name))

    # --- websocket ------------------------------------------------------------------------
    def origin_ok(origin: str | None) -> bool:
        if origin is None:
            return True  # not a browser
        if origin in cfg.allowed_origins:
            return True
        host = urlsplit(origin).hostname or ""
        return host in LOOPBACK or host == cfg.host

    @app.websocket("/ws")
    async def ws(websocket: WebSocket, rate: float = 30.0, token: str | None = None, signals: str | None = None):
        if not origin_ok(websocket.headers.get("origin")):
            await websocket.close(code=1008, reason="origin not allowed")
            return
        await websocket.accept()
        app_ = websocket.app
        if len(app_.state.clients) >= cfg.max_clients:  # counted and refused before any work for it
            await websocket.close(code=1013, reason=f"{cfg.max_clients} clients already watch; try again later")
            return
        hub: Hub = app_.state.hub
        lt: LoopThread = app_.state.loop
        names = tuple(s for s in (signals.split(",") if signals else FRAME_SIGNALS) if s in FRAME_SIGNALS)
        rate = 30.0 if not math.isfinite(rate) else min(60.0, max(1.0, rate))
        can_command = authorized(f"Bearer {token}" if token is not None else None)
        stats = ClientStats(id=id(websocket), rate_hz=rate, can_command=can_command)
        app_.state.clients[stats.id] = stats
        frames: asyncio.Queue = asyncio.Queue(maxsize=CLIENT_QUEUE_FRAMES)
        replies: asyncio.Queue = asyncio.Queue(maxsize=64)
        wake = asyncio.Event()
        outgoing = asyncio.Event()
        aloop = asyncio.get_running_loop()

        def on_command() -> None:  # loop thread
            aloop.call_soon_threadsafe(wake.set)

        hub.add_listener(on_command)

        async def produce() -> None:
            seq = hub.seq
            while True:
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(wake.wait(), 1.0 / rate)
                wake.clear()
                blocks, lost = hub.since(seq, newest=MAX_FRAME_BLOCKS)
                first = blocks[0][0] - 1 if blocks else seq
                if blocks:
                    seq = blocks[-1][0]
                stats.blocks_lost += lost
                state = cache.serialised(
                    ("state", seq, len(app_.state.clients)), lambda: frame_state(state_with_clients(app_))
                )
                sig = cache.serialised(("sig", first, seq, names), lambda b=blocks: frame_signals(cache, b, names))
                frame = (seq, state, sig)
                if frames.full():
                    frames.get_nowait()
                    stats.frames_dropped += 1
                frames.put_nowait(frame)
                outgoing.set()

        async def send() -> None:
            # replies first (never dropped while there is room), then the newest frames
            while True:
                await outgoing.wait()
                outgoing.clear()
                while not replies.empty() or not frames.empty():
                    if not replies.empty():
                        text = json.dumps(replies.get_nowait())
                    else:
                        seq, state, sig = frames.get_nowait()
                        text = "".join(
                            (
                                f'{{"type":"frame","seq":{seq},"dropped_frames":{stats.frames_dropped},'
                                f'"lost_blocks":{stats.blocks_lost},"state":{{',
                                state,
                                "},",
                                sig,
                                "}",
                            )
                        )
                        stats.frames_sent += 1
                    await asyncio.wait_for(websocket.send_text(text), SEND_TIMEOUT_S)

        async def reply(msg: dict) -> None:
            if not replies.full():  # a client flooding us with commands loses replies; we don't stall
                replies.put_nowait(msg)
                outgoing.set()

        async def receive() -> None:
            while True:
                msg = await websocket.receive()
                if msg["type"] == "websocket.disconnect":
                    return
                text = msg.get("text")
                if text is None:
                    await reply(
                        {"type": "error", "id": None, "detail": "binary frames are not accepted; send JSON text"}
                    )
                    continue
                if len(text.encode()) > MAX_WS_MESSAGE_BYTES:
                    await reply({"type": "error", "id": None, "detail": f"message over {MAX_WS_MESSAGE_BYTES} bytes"})
                    continue
                mid = None
                try:
                    raw = json.loads(text)
                    mid = raw.get("id") if isinstance(raw, dict) and isinstance(raw.get("id"), (str, int)) else None
                    message = cm.WsMessage.model_validate_json(text)
                except (ValueError, ValidationError) as exc:
                    await reply({"type": "error", "id": mid, "detail": _short(exc)})
                    continue
                if not can_command:
                    await reply({"type": "error", "id": message.id, "detail": "commands need the token (?token=...)"})
                    continue
                try:
                    body = message.body
                    if isinstance(body, cm.LoadParamsetOp):
                        body = cm.ParamsPatch.model_validate(_get_set(body.name))
                    result = await run(None, body, lt, source="ws")
                    await reply({"type": "ack", "id": message.id, **result})
                except HTTPException as exc:
                    await reply({"type": "error", "id": message.id, "detail": exc.detail})
                except (StribeckError, ValidationError) as exc:
                    await reply({"type": "error", "id": message.id, "detail": _short(exc)})

        tasks = [asyncio.create_task(produce()), asyncio.create_task(send()), asyncio.create_task(receive())]
        try:
            done, _ = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
            for t in done:
                exc = t.exception()
                if exc is not None and not isinstance(exc, (WebSocketDisconnect, TimeoutError)):
                    log.warning("websocket client %s dropped: %r", stats.id, exc, exc_info=exc)
        except WebSocketDisconnect:
            pass
        finally:
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
            hub.remove_listener(on_command)
            app_.state.clients.pop(stats.id, None)
            with contextlib.suppress(RuntimeError, WebSocketDisconnect):
                await websocket.close()

    return app


def _short(exc: Exception) -> str:
    if isinstance(exc, ValidationError):
        return "; ".join(f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}" for e in exc.errors()[:5])
    return str(exc)
