"""The FastAPI app of a started :class:`InferenceService`."""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi
from pydantic.json_schema import models_json_schema

from fsnet.services.infer.http_input import BODY_MODELS, JSON, MULTIPART
from fsnet.services.infer.middleware import BodyLimitMiddleware, MetricsMiddleware
from fsnet.services.infer.problems import install_problem_handlers
from fsnet.services.infer.routes import router
from fsnet.services.infer.service import InferenceService
from fsnet.shared.inference import Problem

_COMPONENT = "#/components/schemas/{model}"
#: How each multipart part is sent (OpenAPI's encoding: the file parts are raw bytes, not base64).
_MULTIPART_ENCODING = {"meta": {"contentType": JSON}, "depth": {"contentType": "image/png"}}


def create_app(service: InferenceService) -> FastAPI:
    app = FastAPI(title="fsnet inference", version="1", description=(
        "Category-level 6D pose and size (FS-Net, FVR) for RGB-D frames, with the client's 2D detections or "
        "the server's detector. "
        "Every estimate is also published on zenoh as fsnet/poses/<camera_id>."))
    app.state.service = service
    install_problem_handlers(app)
    app.add_middleware(BodyLimitMiddleware, max_bytes=service.settings.max_body_bytes)
    app.add_middleware(MetricsMiddleware, metrics=service.metrics)
    app.include_router(router)
    app.openapi = lambda: _openapi(app)  # type: ignore[method-assign]
    return app


def _openapi(app: FastAPI) -> dict[str, Any]:
    """FastAPI's schema plus the request bodies /estimate parses itself (JSON or multipart), from their models."""
    if app.openapi_schema is None:
        schema = get_openapi(title=app.title, version=app.version, description=app.description, routes=app.routes)
        _, defs = models_json_schema([(m, "validation") for m in (*BODY_MODELS.values(), Problem)],
                                     ref_template=_COMPONENT)
        schema.setdefault("components", {}).setdefault("schemas", {}).update(defs["$defs"])
        content = {media: {"schema": {"$ref": _COMPONENT.format(model=model.__name__)}}
                   for media, model in BODY_MODELS.items()}
        content[MULTIPART]["encoding"] = _MULTIPART_ENCODING
        schema["paths"]["/estimate"]["post"]["requestBody"] = {"required": True, "content": content}
        app.openapi_schema = schema
    return app.openapi_schema
