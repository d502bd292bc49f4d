"""The FastAPI application: REST under /api (one router per resource, :mod:`stribeck.server.api`),
frames and commands on /ws (:mod:`stribeck.server.ws`), docs at /docs.

The lifespan owns the loop, the diagnosis jobs and the panel; what the routes need of them is one
:class:`~stribeck.server.api.deps.ServerContext` on ``app.state.ctx``. All websocket tasks run on
the event loop thread, as does the envelope cache.
"""

from __future__ import annotations

import asyncio
import concurrent.futures as cf
import contextlib
import threading
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi_offline import FastAPIOffline

from stribeck.core.recording.store import Store
from stribeck.server import commands as cm
from stribeck.server import realtime, ws
from stribeck.server.api import captures, diagnoses, paramsets, recordings, state
from stribeck.server.api.deps import ServerContext
from stribeck.server.api.limits import UPLOAD_BODY_BYTES, BodyLimit
from stribeck.server.capture.recover import recover_partials
from stribeck.server.commands import CommandError
from stribeck.server.config import ServeConfig
from stribeck.server.foxglove.bridge import FoxgloveBridge
from stribeck.server.frames import EnvelopeCache
from stribeck.server.hub import Hub
from stribeck.server.live import LiveSettings
from stribeck.server.loop.process import LoopProcess
from stribeck.server.loop.thread import LoopThread
from stribeck.server.ratebound import RateBound
from stribeck.server.services.diagnoses import Diagnoses
from stribeck.server.services.paramsets import ParamSets

__all__ = ["UPLOAD_BODY_BYTES", "ServeConfig", "create_app", "started_pool"]

ROUTERS = (state.router, captures.router, recordings.router, diagnoses.router, paramsets.router, ws.router)
"""mounted in this order, which is the order of the OpenAPI document's paths"""

TRIM_EVERY_S = 30.0
"""how often the server hands its heap's free pages back to the kernel [s]"""


async def _trim_heap_every(period_s: float) -> None:
    while await asyncio.sleep(period_s, True):
        await asyncio.to_thread(realtime.trim_heap)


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


async def start_loop(cfg: ServeConfig, hub: Hub) -> LoopThread | LoopProcess:
    """The loop, started, once its first block (which loads the compiled loop) is in the hub."""
    if cfg.loop == "process":
        lt = LoopProcess(hub, LiveSettings(speed=cfg.speed), recordings=cfg.recordings)
    else:
        lt = LoopThread(hub, LiveSettings(speed=cfg.speed), recordings=cfg.recordings)
        lt.capture.writer.ensure_started()  # here, not at the first capture: spawning stalls its caller
    lt.start()
    while hub.seq == 0 and lt.is_alive():
        await asyncio.sleep(0.01)
    if not lt.is_alive():
        raise RuntimeError("the loop did not start: see the log above")
    return lt


def start_foxglove(ctx: ServerContext, cfg: ServeConfig) -> FoxgloveBridge | None:
    """The Foxglove server, started; None where none is asked for or its port is taken (the
    rig serves on without it, and says why)."""
    if cfg.foxglove_port is None:
        return None
    bridge = FoxgloveBridge(ctx, asyncio.get_running_loop(), cfg.host, cfg.foxglove_port)
    try:
        bridge.start()
    except Exception as exc:  # foxglove-sdk raises its own error for a port in use
        print(f"stribeck: no Foxglove server on {cfg.host}:{cfg.foxglove_port}: {exc}", flush=True)
        return None
    return bridge


@asynccontextmanager
async def serving(app: FastAPI, cfg: ServeConfig) -> AsyncIterator[None]:
    """The lifespan: start the loop, the diagnosis jobs and the panel; stop them at the end."""
    hub = Hub()
    asyncio.get_running_loop().set_default_executor(started_pool(IO_THREADS, "server-io"))
    cfg.recordings.mkdir(parents=True, exist_ok=True)
    app.state.recovered = recover_partials(cfg.recordings)  # captures cut short by a crash
    lt = await start_loop(cfg, hub)
    ctx = ServerContext(
        cfg=cfg,
        hub=hub,
        loop=lt,
        diagnoses=Diagnoses(),
        sets=ParamSets(cfg.paramsets),
        store=Store(cfg.recordings),
        cache=EnvelopeCache(),
        clients={},
        rates=RateBound(cfg.commands_per_s),
    )
    app.state.ctx = ctx
    app.state.hub, app.state.loop, app.state.panel = hub, lt, None  # for the entry point and the tests
    app.state.foxglove = None
    if cfg.panel_port is not None and cfg.panel is not None:
        app.state.panel = cfg.panel(lt, hub, cfg, ctx.diagnoses)
    app.state.foxglove = start_foxglove(ctx, cfg)
    with contextlib.suppress(CommandError, TimeoutError):  # the lateness from here on, not the start's
        await asyncio.wait_for(asyncio.wrap_future(lt.submit(cm.ServingOp(), "server")), 10.0)
    realtime.freeze_heap()  # the server's own full collections would delay frames and pages
    trimmer = asyncio.create_task(_trim_heap_every(TRIM_EVERY_S))
    try:
        yield
    finally:
        trimmer.cancel()
        if app.state.foxglove is not None:
            app.state.foxglove.stop()
        if app.state.panel is not None:
            app.state.panel.stop()
        ctx.diagnoses.shutdown()
        lt.shutdown()


async def invalid(request: Request, exc: RequestValidationError) -> JSONResponse:
    """422 with what and where only: FastAPI's own handler echoes the input, which fails on NaN."""
    errors = [{"loc": list(e.get("loc", ())), "msg": e.get("msg"), "type": e.get("type")} for e in exc.errors()]
    return JSONResponse({"detail": errors}, status_code=422)


def create_app(cfg: ServeConfig) -> FastAPI:
    # the docs' scripts and styles come from the fastapi-offline package, not a CDN: lab PCs are often offline
    app = FastAPIOffline(
        title="stribeck",
        summary="Real-time simulated robot drive: live gains, identification, training, tracking.",
        lifespan=lambda app: serving(app, cfg),
    )
    app.add_middleware(BodyLimit)
    app.add_exception_handler(RequestValidationError, invalid)
    for router in ROUTERS:
        app.include_router(router)
    return app
