"""HTTP routes: thin, each one calls the service's shared parts."""

from __future__ import annotations

import time
from typing import Annotated

from fastapi import APIRouter, Depends, Request, Response
from fastapi.responses import JSONResponse
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from fsnet.services.infer.http_input import JSON, read_estimate_input
from fsnet.services.infer.problems import problem_responses
from fsnet.services.infer.service import InferenceService
from fsnet.shared.inference import NotReady, Unauthorized
from fsnet.shared.messages import PoseEstimate
from fsnet.shared.messages.operations import (
    DetectorMetadata,
    LiveResponse,
    LoadStatus,
    ModelMetadata,
    ReadyResponse,
    TensorSpec,
)
from fsnet.shared.security.api_key import api_key_matches


def get_service(request: Request) -> InferenceService:
    return request.app.state.service


ServiceDep = Annotated[InferenceService, Depends(get_service)]
BearerDep = Annotated[HTTPAuthorizationCredentials | None, Depends(HTTPBearer(auto_error=False))]


def require_api_key(service: ServiceDep, credentials: BearerDep) -> None:
    token = credentials.credentials.encode() if credentials is not None else None
    if not api_key_matches(service.settings.api_key, token):
        raise Unauthorized("POST /estimate needs 'Authorization: Bearer <FSNET_API_KEY>'")


router = APIRouter()


# The body is read by read_estimate_input, not by FastAPI: app.py adds its schema from its models.
@router.post("/estimate", response_model=PoseEstimate, dependencies=[Depends(require_api_key)],
             responses=problem_responses(400, 401, 408, 413, 415, 422, 503, 504))
async def estimate(request: Request, service: ServiceDep) -> Response:
    """Estimate the 6D pose and size of every detection in an RGB-D frame (JSON or multipart); without
    detections, of every object the server's 2D detector finds."""
    started = time.monotonic()
    # No local for the decoded frame: the estimator lets its depth image go once it is cropped.
    _, payload = await service.estimator.estimate_async(await read_estimate_input(request), started)
    return Response(payload, media_type=JSON)


@router.get("/v2/health/live", response_model=LiveResponse)
def live() -> LiveResponse:
    """The process is up and answering."""
    return LiveResponse(live=True)


@router.get("/v2/health/ready", response_model=ReadyResponse, responses={503: {"model": ReadyResponse}})
def ready(service: ServiceDep) -> JSONResponse:
    """Ready once a model is loaded and warmed up; 503 until then."""
    model = service.registry.current
    if model is None:
        body = ReadyResponse(ready=False, detail="no model is loaded yet")
        return JSONResponse(body.model_dump(), status_code=503,
                            headers={"Retry-After": str(NotReady.retry_after_s)})
    return JSONResponse(ReadyResponse(ready=True, model_version=model.info.version).model_dump())


@router.get("/v2/models/fsnet", response_model=ModelMetadata)
def model_metadata(service: ServiceDep) -> ModelMetadata:
    """The served model: version, preset, categories, rotation representation, last load attempt."""
    registry = service.registry
    event = registry.last_event
    last = LoadStatus(**vars(event)) if event is not None else None
    model = registry.current
    if model is None:
        return ModelMetadata(ready=False, loading=registry.loading, versions=[], last_load=last)
    info = model.info
    return ModelMetadata(
        ready=True, loading=registry.loading, versions=[info.version], version=info.version, preset=info.preset,
        representation=info.representation, categories=list(info.categories), n_points=info.n_points,
        sha256=info.sha256, origin=info.origin, last_load=last,
        inputs=[TensorSpec(name="points_cam_m", datatype="FP32", shape=[-1, info.n_points, 3]),
                TensorSpec(name="category", datatype="INT64", shape=[-1])],
        outputs=[TensorSpec(name="rotation", datatype="FP32", shape=[-1, 3, 3]),
                 TensorSpec(name="translation_m", datatype="FP32", shape=[-1, 3]),
                 TensorSpec(name="size_m", datatype="FP32", shape=[-1, 3])])


@router.get("/v2/models/detector", response_model=DetectorMetadata)
def detector_metadata(service: ServiceDep) -> DetectorMetadata:
    """The 2D detector used when a request brings no detections, and its last load attempt."""
    slot = service.detectors
    if slot is None:
        return DetectorMetadata(enabled=False, ready=False)
    event = slot.last_event
    last = LoadStatus(**vars(event)) if event is not None else None
    detector = slot.current
    if detector is None:
        return DetectorMetadata(enabled=True, ready=False, last_load=last)
    config = detector.config
    return DetectorMetadata(enabled=True, ready=True, version=slot.version, input=config.input,
                            max_side_px=config.max_side_px, stages=2 if detector.classifier_config else 1,
                            categories=list(config.categories),
                            origin=detector.source, last_load=last)


@router.get("/metrics", response_class=Response, responses={200: {"content": {"text/plain": {}}}})
def metrics(service: ServiceDep) -> Response:
    """Prometheus metrics."""
    body, content_type = service.metrics.exposition()
    return Response(body, media_type=content_type)
