"""The FastAPI app of a started :class:`InferenceService`."""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi
from pydantic.json_schema import models_json_schema

from services.infer.middleware import BodyLimitMiddleware, MetricsMiddleware
from services.infer.problems import install_problem_handlers
from services.infer.routes import router
from services.infer.service import InferenceService
from shared.inference import EstimateMeta, Problem
from shared.messages import EstimateRequest

_MULTIPART_SCHEMA = {
    "type": "object", "required": ["meta", "depth"], "additionalProperties": False,
    "properties": {
        "meta": {"$ref": "#/components/schemas/EstimateMeta"},
        "depth": {"type": "string", "format": "binary", "description": "16-bit PNG"},
        "rgb": {"type": "string", "format": "binary", "description": "8-bit PNG or JPEG"},
    },
}


def create_app(service: InferenceService) -> FastAPI:
    app = FastAPI(title="fsnet inference", version="1", description=(
        "Category-level 6D pose and size (FS-Net, FVR) for RGB-D frames with 2D detections. "
        "Every estimate is also published on zenoh as fsnet/poses/<camera_id>."))
    app.state.service = service
    install_problem_handlers(app)
    app.add_middleware(BodyLimitMiddleware, max_bytes=service.settings.max_body_bytes)
    app.add_middleware(MetricsMiddleware, metrics=service.metrics)
    app.include_router(router)
    app.openapi = lambda: _openapi(app)  # type: ignore[method-assign]
    return app


def _openapi(app: FastAPI) -> dict[str, Any]:
    """FastAPI's schema plus the request bodies /estimate parses itself (JSON or multipart)."""
    if app.openapi_schema is None:
        schema = get_openapi(title=app.title, version=app.version, description=app.description, routes=app.routes)
        _, defs = models_json_schema([(m, "validation") for m in (EstimateRequest, EstimateMeta, Problem)],
                                     ref_template="#/components/schemas/{model}")
        components = schema.setdefault("components", {}).setdefault("schemas", {})
        components.update(defs["$defs"])
        components["EstimateMultipart"] = _MULTIPART_SCHEMA
        app.openapi_schema = schema
    return app.openapi_schema
