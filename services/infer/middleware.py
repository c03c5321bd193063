"""Pure ASGI middleware (no per-request task or body copy): body size limit and request metrics."""

from __future__ import annotations

import logging
import time

from starlette.requests import ClientDisconnect
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from fsnet.shared.inference import InferenceMetrics, PayloadTooLarge

log = logging.getLogger(__name__)


class BodyLimitMiddleware:
    """413 for a body over ``max_bytes``: at once from Content-Length, else while it streams in.

    uvicorn sets no limit of its own. The streamed check raises :class:`PayloadTooLarge` from the
    route's read, so the problem handlers answer it like any other error.
    """

    def __init__(self, app: ASGIApp, max_bytes: int):
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        limit = self.max_bytes
        declared = dict(scope["headers"]).get(b"content-length", b"")
        if declared.isdigit() and int(declared) > limit:
            receive = _fail_at_once(declared.decode(), limit)
        else:
            receive = _counting(receive, limit)
        await self.app(scope, receive, send)


def _too_large(size: str, limit: int) -> PayloadTooLarge:
    return PayloadTooLarge(f"the body is {size} bytes; the limit is {limit} bytes (FSNET_MAX_BODY_MB)")


def _fail_at_once(size: str, limit: int) -> Receive:
    async def receive() -> Message:
        raise _too_large(size, limit)
    return receive


def _counting(receive: Receive, limit: int) -> Receive:
    total = 0

    async def counted() -> Message:
        nonlocal total
        message = await receive()
        if message["type"] == "http.request":
            total += len(message.get("body", b""))
            if total > limit:
                raise _too_large(f"over {limit}", limit)
        return message
    return counted


class MetricsMiddleware:
    """Latency per route template and responses per status (unknown paths share one label).

    A request whose connection closed while the app read its body (the client went away, or its
    body timed out) counts as status ``disconnected``: nobody is left to answer, so it ends here
    without a response or a traceback.
    """

    def __init__(self, app: ASGIApp, metrics: InferenceMetrics):
        self.app = app
        self.metrics = metrics

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        started = time.perf_counter()
        status: int | str = 500

        async def send_status(message: Message) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = message["status"]
            await send(message)

        try:
            await self.app(scope, receive, send_status)
        except ClientDisconnect:
            status = "disconnected"
            log.debug("%s %s: the connection closed before the request body arrived", scope["method"], scope["path"])
        finally:
            route = getattr(scope.get("route"), "path", "unmatched")
            self.metrics.request_seconds.labels(route=route, method=scope["method"]).observe(
                time.perf_counter() - started)
            self.metrics.responses.labels(route=route, status=str(status)).inc()
