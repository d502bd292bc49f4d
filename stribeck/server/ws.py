"""The websocket on /ws: frames at the client's rate, and commands with their replies.

Each client is a :class:`WsClient` whose three parts run as tasks on the event loop thread:
``produce`` (a frame from the hub's newest blocks, at the client's rate or at once after a
command), ``send`` (replies first, then the frames) and ``receive`` (commands). The first to
end (a disconnect, a send that stalls past SEND_TIMEOUT_S) ends the others.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
from urllib.parse import urlsplit

from fastapi import APIRouter, WebSocket
from pydantic import ValidationError
from starlette.websockets import WebSocketDisconnect

from stribeck.server import commands as cm
from stribeck.server.api.deps import ClientStats, Ctx, ServerContext, rate_key, short_error
from stribeck.server.api.run import RefusedError, run_command
from stribeck.server.exposure import is_loopback
from stribeck.server.frames import (
    FRAME_SIGNALS,
    Ack,
    ErrorReply,
    Frame,
    Reply,
    frame_signals,
    frame_state,
)

log = logging.getLogger("stribeck.api")

router = APIRouter()

MAX_WS_MESSAGE_BYTES = 64 * 1024
MAX_FRAME_BLOCKS = 256
"""the newest blocks one frame covers at most (1.3 s at x1; a frame at 30 Hz holds about 7): a
client whose frames fell behind (a starved event loop) skips to the newest, counted in
``lost_blocks``, instead of merging thousands of blocks per frame and falling further behind"""
CLIENT_QUEUE_FRAMES = 8
"""frames waiting for a slow client; one more drops its oldest (counted in ``dropped_frames``)"""
CLIENT_QUEUE_REPLIES = 64
"""replies waiting for a client; past it, that client's messages are read no further until it
reads its replies (none is dropped, and the others and the loop go on)"""
SEND_TIMEOUT_S = 10.0


class WsClient:
    """One websocket client, accepted; :meth:`serve` runs it until it goes."""

    def __init__(
        self,
        websocket: WebSocket,
        ctx: ServerContext,
        rate_hz: float,
        names: tuple[str, ...],
        can_command: bool,
        rate_key: tuple,
    ) -> None:
        self.websocket, self.ctx = websocket, ctx
        self.rate_hz, self.names, self.can_command = rate_hz, names, can_command
        self.stats = ClientStats(id=id(websocket), rate_hz=rate_hz, can_command=can_command)
        self.rate_key = rate_key
        """whose rate bound its commands count against (see :func:`rate_key`)"""
        self.frames: asyncio.Queue[tuple[int, str, str]] = asyncio.Queue(maxsize=CLIENT_QUEUE_FRAMES)
        """(seq, state, signals) as :class:`Frame` takes them; its counters are read when it is sent"""
        self.replies: asyncio.Queue[Reply] = asyncio.Queue(maxsize=CLIENT_QUEUE_REPLIES)
        self.wake = asyncio.Event()
        """set by the loop thread after each command, so that its effect shows in the next frame"""
        self.outgoing = asyncio.Event()
        self._aloop = asyncio.get_running_loop()

    def _on_command(self) -> None:  # loop thread
        self._aloop.call_soon_threadsafe(self.wake.set)

    async def serve(self) -> None:
        self.ctx.clients[self.stats.id] = self.stats
        self.ctx.hub.add_listener(self._on_command)
        tasks = [asyncio.create_task(part()) for part in (self.produce, self.send, self.receive)]
        try:
            done, _ = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
            for t in done:
                exc = t.exception()
                if exc is not None and not isinstance(exc, (WebSocketDisconnect, TimeoutError)):
                    log.warning("websocket client %s dropped: %r", self.stats.id, exc, exc_info=exc)
        except WebSocketDisconnect:
            pass
        finally:
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
            self.ctx.hub.remove_listener(self._on_command)
            self.ctx.clients.pop(self.stats.id, None)
            with contextlib.suppress(RuntimeError, WebSocketDisconnect):
                await self.websocket.close()

    async def produce(self) -> None:
        hub, cache, names = self.ctx.hub, self.ctx.cache, self.names
        seq = hub.seq
        while True:
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self.wake.wait(), 1.0 / self.rate_hz)
            self.wake.clear()
            blocks, lost = hub.since(seq, newest=MAX_FRAME_BLOCKS)
            first = blocks[0][0] - 1 if blocks else seq
            if blocks:
                seq = blocks[-1][0]
            self.stats.blocks_lost += lost
            if hub.state() is None:  # nothing published yet
                continue
            state = cache.serialised(("state", seq, len(self.ctx.clients)), lambda: frame_state(self.ctx.state()))
            sig = cache.serialised(("sig", first, seq, names), lambda b=blocks: frame_signals(cache, b, names))
            if self.frames.full():
                self.frames.get_nowait()
                self.stats.frames_dropped += 1
            self.frames.put_nowait((seq, state, sig))
            self.outgoing.set()

    async def send(self) -> None:
        while True:
            await self.outgoing.wait()
            self.outgoing.clear()
            while not self.replies.empty() or not self.frames.empty():
                await asyncio.wait_for(self.websocket.send_text(self._next_text()), SEND_TIMEOUT_S)

    def _next_text(self) -> str:
        """The next message to send: a reply (never dropped), else the oldest frame."""
        if not self.replies.empty():
            return self.replies.get_nowait().to_json()
        seq, state, sig = self.frames.get_nowait()
        self.stats.frames_sent += 1
        return Frame(seq, self.stats.frames_dropped, self.stats.blocks_lost, state, sig).to_json()

    async def receive(self) -> None:
        while True:
            msg = await self.websocket.receive()
            if msg["type"] == "websocket.disconnect":
                return
            reply = await self.answer(msg.get("text"))
            self.outgoing.set()
            # a client that does not read its replies is read no further until it does: none is lost
            await self.replies.put(reply)
            self.outgoing.set()
            if isinstance(reply, ErrorReply) and reply.retry_after_s:
                # past its rate bound, a client is read no further until it may send again: its
                # flood waits in its own socket, and costs the server nothing meanwhile
                await asyncio.sleep(reply.retry_after_s)

    async def answer(self, text: str | None) -> Reply:
        """The reply to one message: an error, or the ack of the command it carried."""
        if text is None:
            return ErrorReply(None, "binary frames are not accepted; send JSON text")
        if len(text.encode()) > MAX_WS_MESSAGE_BYTES:
            return ErrorReply(None, f"message over {MAX_WS_MESSAGE_BYTES} bytes")
        mid = None
        try:
            raw = json.loads(text)
            mid = raw.get("id") if isinstance(raw, dict) and isinstance(raw.get("id"), (str, int)) else None
            message = cm.WsMessage.model_validate_json(text)
        except (ValueError, ValidationError) as exc:
            return ErrorReply(mid, short_error(exc))
        if not self.can_command:
            return ErrorReply(message.id, "commands need the token (?token=...)")
        wait = 0.0 if isinstance(message.body, cm.StopOp) else self.ctx.rates.wait_s(self.rate_key)
        if wait > 0:
            return ErrorReply(message.id, self.ctx.rates.refusal(wait), retry_after_s=wait)
        try:
            return Ack(message.id, await run_command(self.ctx, message.body, source="ws"))
        except RefusedError as exc:
            return ErrorReply(message.id, str(exc))


def origin_ok(ctx: ServerContext, origin: str | None) -> bool:
    """Whether a browser on ``origin`` may connect: loopback, the server's host, or one allowed."""
    if origin is None:
        return True  # not a browser
    if origin in ctx.cfg.allowed_origins:
        return True
    host = urlsplit(origin).hostname or ""
    return is_loopback(host) or host == ctx.cfg.host


@router.websocket("/ws")
async def ws(websocket: WebSocket, ctx: Ctx, rate: float = 30.0, token: str | None = None, signals: str | None = None):
    if not origin_ok(ctx, websocket.headers.get("origin")):
        await websocket.close(code=1008, reason="origin not allowed")
        return
    await websocket.accept()
    cfg = ctx.cfg
    if len(ctx.clients) >= cfg.max_clients:  # counted and refused before any work for it
        await websocket.close(code=1013, reason=f"{cfg.max_clients} clients already watch; try again later")
        return
    names = tuple(s for s in (signals.split(",") if signals else FRAME_SIGNALS) if s in FRAME_SIGNALS)
    rate = 30.0 if not math.isfinite(rate) else min(60.0, max(1.0, rate))
    header = f"Bearer {token}" if token is not None else None
    await WsClient(websocket, ctx, rate, names, ctx.authorized(header), rate_key(websocket, header)).serve()
