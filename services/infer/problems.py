"""Every error as ``application/problem+json`` (RFC 9457), with FastAPI's defaults replaced."""

from __future__ import annotations

import logging

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from fsnet.shared.inference import PROBLEM_JSON, InferenceError, InvalidInput, NotReady, Unauthorized

log = logging.getLogger(__name__)


def problem_response(error: InferenceError, request: Request) -> JSONResponse:
    headers = {}
    if isinstance(error, NotReady):
        headers["Retry-After"] = str(error.retry_after_s)
    if isinstance(error, Unauthorized):
        headers["WWW-Authenticate"] = "Bearer"
    return JSONResponse(error.problem_json(request.url.path), status_code=error.status, media_type=PROBLEM_JSON,
                        headers=headers)


class _HTTPError(InferenceError):
    """Starlette's own errors (404, 405, malformed multipart 400) re-dressed as problems."""

    def __init__(self, status: int, detail: str):
        super().__init__(detail)
        self.status, self.slug, self.title = status, f"http-{status}", detail


async def _inference_error(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, InferenceError)
    if exc.status >= 500 and not isinstance(exc, NotReady):
        log.error("%s %s: %s", request.method, request.url.path, exc.detail)
    return problem_response(exc, request)


async def _validation_error(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, RequestValidationError)
    parts = [f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}" for e in exc.errors()[:3]]
    return problem_response(InvalidInput("; ".join(parts) or "invalid request"), request)


async def _http_error(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, StarletteHTTPException)
    response = problem_response(_HTTPError(exc.status_code, str(exc.detail)), request)
    response.headers.update(exc.headers or {})
    return response


async def _unexpected(request: Request, exc: Exception) -> JSONResponse:
    log.exception("unhandled error on %s %s", request.method, request.url.path)
    return problem_response(InferenceError(f"internal error ({type(exc).__name__})"), request)


def install_problem_handlers(app: FastAPI) -> None:
    app.add_exception_handler(InferenceError, _inference_error)
    app.add_exception_handler(RequestValidationError, _validation_error)
    app.add_exception_handler(StarletteHTTPException, _http_error)
    app.add_exception_handler(Exception, _unexpected)


def problem_responses(*statuses: int) -> dict[int | str, dict]:
    """OpenAPI ``responses`` entries for the given error statuses."""
    schema = {"$ref": "#/components/schemas/Problem"}
    return {s: {"description": _DESCRIPTIONS[s], "content": {PROBLEM_JSON: {"schema": schema}}} for s in statuses}


_DESCRIPTIONS = {
    400: "undecodable body, base64 or image", 401: "missing or wrong API key",
    408: "the body did not arrive within FSNET_HTTP_BODY_TIMEOUT_S",
    413: "body over the limit, or images over the pixel budget (FSNET_MAX_IMAGE_PIXELS)",
    415: "content type other than application/json or multipart/form-data",
    422: "malformed fields, unknown category, image size not matching the intrinsics, no detections",
    503: "no model loaded, or the inference queue is full (see Retry-After)", 504: "deadline exceeded",
}
