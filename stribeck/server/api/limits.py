"""Request body limits: a small default, room for an upload where one is taken."""

from __future__ import annotations

from fastapi import HTTPException
from fastapi.responses import JSONResponse

from stribeck.core.recording.store import UPLOAD_MAX_BYTES

MAX_BODY_BYTES = 64 * 1024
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
