"""What the routes share: the server's context (on ``app.state.ctx``, made by the lifespan), the
token check, and the hand-off of a command to the loop.

Handlers never touch the simulation: they validate, put the command on the loop's queue
(:meth:`ServerContext.run`) and await its answer. Every handler and dependency here is ``async``:
a plain ``def`` would run on a pool thread.
"""

from __future__ import annotations

import asyncio
import hmac
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Annotated, Any

from fastapi import Depends, HTTPException, Request
from pydantic import ValidationError
from starlette.requests import HTTPConnection

from stribeck.core.recording.store import RECORDING_NAME, NotFoundError, Store
from stribeck.server.commands import CommandError, LoopBusyError
from stribeck.server.config import ServeConfig
from stribeck.server.frames import EnvelopeCache
from stribeck.server.hub import Hub
from stribeck.server.ratebound import RateBound
from stribeck.server.services.diagnoses import Diagnoses
from stribeck.server.services.paramsets import ParamSets
from stribeck.server.state import LoopState, WsClient

if TYPE_CHECKING:
    import re
    from pathlib import Path

    from stribeck.server.loop.process import LoopProcess
    from stribeck.server.loop.thread import LoopThread

COMMAND_TIMEOUT_S = 10.0
"""how long a handler waits for the loop to apply its command [s]; then 503"""


@dataclass
class ClientStats:
    """A websocket client's figures, as GET /api/state lists them (the client updates them)."""

    id: int
    rate_hz: float
    can_command: bool
    frames_sent: int = 0
    frames_dropped: int = 0
    blocks_lost: int = 0
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class ServerContext:
    """The handles the routes and the websocket clients need. Read on the event loop thread;
    the hub and the loop guard their own state, ``clients`` and ``cache`` are touched from the
    event loop thread only."""

    cfg: ServeConfig
    hub: Hub
    loop: LoopThread | LoopProcess
    diagnoses: Diagnoses
    sets: ParamSets
    store: Store
    cache: EnvelopeCache
    """frames' envelopes and serialisations, shared by all websocket clients"""
    clients: dict[int, ClientStats]
    """the websocket clients watching now, by id"""
    rates: RateBound
    """each client's command rate bound (websocket, HTTP and Foxglove clients)"""

    def authorized(self, header: str | None) -> bool:
        """Whether an Authorization header value may command (any, on a server without a token)."""
        if not self.cfg.token:
            return True
        return header is not None and hmac.compare_digest(header.encode(), f"Bearer {self.cfg.token}".encode())

    def loop_state(self) -> LoopState:
        """The loop's state as it last published it; 503 before its first block."""
        st = self.hub.state()
        if st is None:
            raise HTTPException(503, "the loop has not published its state yet")
        return st

    def params(self) -> dict:
        """The live settings as the loop last published them."""
        return self.loop_state().params

    def state(self) -> LoopState:
        """The loop's state, with the websocket clients that watch it."""
        clients = [
            WsClient(id=c.id, rate_hz=c.rate_hz, frames_sent=c.frames_sent, frames_dropped=c.frames_dropped)
            for c in self.clients.values()
        ]
        return self.loop_state().replace(clients=clients)

    async def run(self, command: Any, source: str = "rest") -> dict:
        """Hand ``command`` to the loop and wait for it to be applied: ``applied_at_s`` and the
        loop's details; 409 if the loop refused it, 503 if it did not answer in time."""
        try:
            future = self.loop.submit(command, source)
            applied = await asyncio.wait_for(asyncio.wrap_future(future), COMMAND_TIMEOUT_S)
        except LoopBusyError as exc:
            raise HTTPException(503, str(exc), headers={"Retry-After": "1"}) from None
        except CommandError as exc:
            raise HTTPException(409, str(exc)) from None
        except TimeoutError:
            raise HTTPException(503, "the loop did not answer in 10 s") from None
        return {"applied_at_s": applied.applied_at_s, **applied.detail}

    def recording_path(self, name: str, pattern: re.Pattern = RECORDING_NAME) -> Path:
        """The file ``name`` (a name ``pattern`` matches) inside the recordings folder, or 404/400:
        no way out of it."""
        try:
            return self.store.path(name, pattern)
        except NotFoundError as exc:  # (a ValueError too: first)
            raise HTTPException(404, str(exc)) from None
        except ValueError as exc:
            raise HTTPException(400, str(exc)) from None


async def context(conn: HTTPConnection) -> ServerContext:
    return conn.app.state.ctx


Ctx = Annotated[ServerContext, Depends(context)]
"""a route's parameter that receives the server's context"""


async def require_token(request: Request, ctx: Ctx) -> None:
    """The token from the Authorization header, or from ``?token=`` (the URL the server prints);
    then the client's rate bound (an HTTP client is its address and token; a stop is never
    refused)."""
    query = request.query_params.get("token")
    header = request.headers.get("authorization") or (f"Bearer {query}" if query is not None else None)
    if not ctx.authorized(header):
        raise HTTPException(401, "this server needs a token for commands: Authorization: Bearer <token>, or ?token=")
    if request.url.path == STOP_PATH:
        return
    wait = ctx.rates.wait_s(rate_key(request, header))
    if wait > 0:
        raise HTTPException(429, ctx.rates.refusal(wait), headers={"Retry-After": str(math.ceil(wait))})


STOP_PATH = "/api/stop"


def rate_key(conn: HTTPConnection, header: str | None) -> tuple:
    """Who a command's rate bound counts it against: the client's address and the token it
    offered (the websocket's and HTTP's alike)."""
    return (conn.client.host if conn.client else None, header)


AUTH = [Depends(require_token)]
"""``dependencies=AUTH`` on a route that changes anything"""


def short_error(exc: Exception) -> str:
    """An error as one line: a validation error's first five places and messages."""
    if isinstance(exc, ValidationError):
        return "; ".join(f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}" for e in exc.errors()[:5])
    return str(exc)
