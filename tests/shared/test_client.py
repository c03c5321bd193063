"""The Python client without a server: its input checks, the body it builds, how it reads answers and errors
(through ``httpx.MockTransport``), and that importing it loads no torch. Against a real server:
tests/services/test_client.py."""

from __future__ import annotations

import asyncio
import inspect
import json
import re
import subprocess
import sys
from pathlib import Path

import httpx
import numpy as np
import pytest

from fsnet.shared.client import AsyncFSNetClient, ClientProblemError, FSNetClient, ProblemError, ServerProblemError
from fsnet.shared.client.client import DETECTOR_PATH, ESTIMATE_PATH, LIVE_PATH, MODEL_PATH, READY_PATH
from fsnet.shared.client.errors import DETAIL_CHARS
from fsnet.shared.messages import REAL275_INTRINSICS, EstimateMeta, EstimateRequest, Intrinsics
from fsnet.shared.messages.problem import PROBLEM_JSON

OPENAPI = Path(__file__).resolve().parents[2] / "docs" / "schemas" / "openapi.json"
H, W = 48, 64
INTR = Intrinsics(fx=60.0, fy=60.0, cx=31.5, cy=23.5, width=W, height=H)
BOX = {"category": "mug", "bbox_xyxy": [10, 10, 30, 30]}


def depth(value_m: float = 0.8, shape: tuple[int, ...] = (H, W), dtype: type = np.float32) -> np.ndarray:
    return np.full(shape, value_m, dtype=dtype)


class Recorder:
    """A transport that records what the client sent and answers with ``response`` (``httpx.Response``
    keyword arguments)."""

    def __init__(self, **response):
        self.requests: list[httpx.Request] = []
        self.response = {"status_code": 200, **response}

    def __call__(self, request: httpx.Request) -> httpx.Response:
        self.requests.append(request)
        return httpx.Response(**self.response)


def client_with(recorder: Recorder, **options) -> FSNetClient:
    return FSNetClient("http://fsnet.test", transport=httpx.MockTransport(recorder), **options)


def test_importing_the_client_loads_no_torch():
    probe = "import sys, fsnet.shared.client; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


INPUT_ERRORS = {
    "depth not 2-D": (dict(depth_m=depth(shape=(H, W, 1))), "depth_m must be an (H, W) array"),
    "depth integer": (dict(depth_m=depth(0, dtype=np.uint16)), "depth_m must be floating-point metres"),
    "depth infinite": (dict(depth_m=np.where(np.eye(H, W) > 0, np.inf, 0.8)), "infinite"),
    "depth negative": (dict(depth_m=depth(-0.1)), "negative values"),
    "depth too far": (dict(depth_m=depth(70.0)), "beyond the 65.535 m"),
    "rgb grey": (dict(rgb=np.zeros((H, W), np.uint8)), "rgb must be an (H, W, 3)"),
    "rgb float": (dict(rgb=np.zeros((H, W, 3), np.float32)), "rgb must be uint8"),
    "rgb size": (dict(rgb=np.zeros((H // 2, W // 2, 3), np.uint8)), "rgb is 32x24 but depth_m is 64x48"),
    "intrinsics size": (dict(intrinsics=REAL275_INTRINSICS), "intrinsics are for a 640x480 image but depth_m is 64x48"),
    "K shape": (dict(intrinsics=np.eye(4)), "3x3 camera matrix"),
    "K skew": (dict(intrinsics=[[60, 1, 31.5], [0, 60, 23.5], [0, 0, 1]]), "no skew"),
    "K focal": (dict(intrinsics=[[0.1, 0, 31.5], [0, 60, 23.5], [0, 0, 1]]), "intrinsics: fx"),
    "intrinsics dict": (dict(intrinsics={"fx": 60.0}), "intrinsics: fy: Field required"),
    "no detections": (dict(detections=[]), "detections is an empty list"),
    "unknown category": (dict(detections=[{"category": "dog", "bbox_xyxy": [0, 0, 5, 5]}]),
                         "request: detections.0.category"),
    "short box": (dict(detections=[{"category": "mug", "bbox_xyxy": [0, 0, 5]}]), "detections.0.bbox_xyxy"),
    "min_score": (dict(min_score=1.5), "request: min_score"),
    "max_objects": (dict(max_objects=0), "request: max_objects"),
    "camera id": (dict(camera_id="a/b"), "camera_id 'a/b' is not a valid key chunk"),
    "depth scale": (dict(depth_scale_m=0.0), "request: depth_scale_m"),
}


@pytest.mark.parametrize("case", INPUT_ERRORS, ids=list(INPUT_ERRORS))
def test_bad_inputs_are_refused_before_anything_is_sent(case):
    changes, message = INPUT_ERRORS[case]
    recorder = Recorder()
    arguments = {"depth_m": depth(), "intrinsics": INTR, "detections": [BOX], **changes}
    with client_with(recorder) as client, pytest.raises(ValueError, match=re.escape(message)):
        client.estimate(**arguments)
    assert recorder.requests == []


def test_an_unknown_encoding_is_refused_at_construction():
    with pytest.raises(ValueError, match="encoding must be one of"):
        FSNetClient("http://fsnet.test", encoding="xml")


def test_every_default_of_estimate_is_the_schema_default():
    for method in (FSNetClient.estimate, AsyncFSNetClient.estimate):
        defaults = {name: p.default for name, p in inspect.signature(method).parameters.items()
                    if p.kind is p.KEYWORD_ONLY}
        assert defaults == {name: EstimateMeta.model_fields[name].default for name in defaults}
        assert set(defaults) == set(EstimateMeta.model_fields) - {"schema_version", "intrinsics", "detections"}


def sent_json(recorder: Recorder) -> EstimateRequest:
    (request,) = recorder.requests
    assert request.url.path == ESTIMATE_PATH and request.headers["content-type"] == "application/json"
    return EstimateRequest.model_validate_json(request.content)


def test_the_json_body_is_an_estimate_request_with_the_callers_values():
    recorder = Recorder(status_code=422, headers={"content-type": PROBLEM_JSON}, json={"detail": "stop here"})
    K = INTR.matrix()
    with client_with(recorder, encoding="json") as client, pytest.raises(ClientProblemError):
        client.estimate(depth(0.8125), K, rgb=np.zeros((H, W, 3), np.uint8), camera_id="left", stamp_ns=7,
                        detections=[BOX], depth_scale_m=0.0005)
    request = sent_json(recorder)
    assert request.intrinsics == INTR and request.camera_id == "left" and request.stamp_ns == 7
    assert request.depth.scale_m == 0.0005 and request.rgb is not None
    assert [d.model_dump() for d in request.detections] == [{**BOX, "score": 1.0, "mask": None}]
    assert (request.min_score, request.max_objects) == (EstimateMeta.model_fields["min_score"].default,
                                                        EstimateMeta.model_fields["max_objects"].default)


def test_without_detections_the_request_says_null_and_carries_the_limits():
    recorder = Recorder(status_code=422, headers={"content-type": PROBLEM_JSON}, json={"detail": "stop here"})
    with client_with(recorder, encoding="json") as client, pytest.raises(ClientProblemError):
        client.estimate(depth(), INTR, min_score=0.0, max_objects=3)
    request = sent_json(recorder)
    assert request.detections is None and (request.min_score, request.max_objects) == (0.0, 3)


def test_the_multipart_body_has_the_meta_and_the_raw_pngs():
    recorder = Recorder(status_code=422, headers={"content-type": PROBLEM_JSON}, json={"detail": "stop here"})
    with client_with(recorder) as client, pytest.raises(ClientProblemError):
        client.estimate(depth(), INTR, rgb=np.zeros((H, W, 3), np.uint8), detections=[BOX])
    (request,) = recorder.requests
    assert request.headers["content-type"].startswith("multipart/form-data; boundary=")
    body = request.content
    assert b'name="meta"' in body and b'name="depth"; filename="depth.png"' in body
    assert b'name="rgb"; filename="rgb.png"' in body and body.count(b"\x89PNG") == 2


def test_the_api_key_is_a_bearer_token():
    recorder = Recorder(json={"live": True})
    with client_with(recorder, api_key="s3cret") as client:
        assert client.live().live is True
    assert recorder.requests[0].headers["authorization"] == "Bearer s3cret"


def test_a_problem_is_raised_with_its_fields():
    problem = {"type": "urn:fsnet:problem:queue-full", "title": "Inference queue full", "status": 503,
               "detail": "the queue holds 64 requests", "instance": "/estimate", "retry_after_s": 1}
    recorder = Recorder(status_code=503, headers={"content-type": PROBLEM_JSON}, content=json.dumps(problem))
    with client_with(recorder) as client, pytest.raises(ServerProblemError) as raised:
        client.estimate(depth(), INTR, detections=[BOX])
    error = raised.value
    assert (error.status, error.type, error.title, error.detail, error.instance, error.retry_after_s) == (
        503, problem["type"], problem["title"], problem["detail"], "/estimate", 1)
    assert error.problem == problem and error.response.status_code == 503
    assert str(error) == "503 Inference queue full: the queue holds 64 requests"


def test_a_body_that_is_no_problem_still_raises_with_its_text():
    recorder = Recorder(status_code=503, headers={"content-type": "text/plain", "retry-after": "3"},
                        text="Service Unavailable")
    with client_with(recorder) as client, pytest.raises(ServerProblemError) as raised:
        client.model_info()
    error = raised.value
    assert error.problem is None and error.type == "about:blank"
    assert (error.title, error.detail, error.retry_after_s) == ("Service Unavailable", "Service Unavailable", 3)


def test_a_long_page_is_cut_in_the_detail_and_kept_in_the_response():
    page = "<html>" + "x" * 5000 + "</html>"
    recorder = Recorder(status_code=502, headers={"content-type": "text/html"}, text=page)
    with client_with(recorder) as client, pytest.raises(ServerProblemError) as raised:
        client.detector_info()
    assert len(raised.value.detail) == DETAIL_CHARS + 3 and raised.value.response.text == page


def test_a_problem_label_on_a_body_that_is_not_json_gives_its_text():
    recorder = Recorder(status_code=404, headers={"content-type": PROBLEM_JSON}, text="nothing here")
    with client_with(recorder) as client, pytest.raises(ClientProblemError) as raised:
        client.live()
    assert raised.value.problem is None and raised.value.detail == "nothing here"
    assert raised.value.title == "Not Found"


def test_a_redirect_is_not_followed_but_raised():
    recorder = Recorder(status_code=307, headers={"location": "http://elsewhere/"})
    with client_with(recorder) as client, pytest.raises(ProblemError) as raised:
        client.live()
    assert type(raised.value) is ProblemError and raised.value.status == 307


def test_not_ready_is_an_answer_and_wait_ready_times_out():
    recorder = Recorder(status_code=503, headers={"retry-after": "5"},
                        json={"ready": False, "model_version": None, "detail": "no model is loaded yet"})
    with client_with(recorder) as client:
        answer = client.ready()
        assert answer.ready is False and answer.detail == "no model is loaded yet"
        with pytest.raises(TimeoutError, match=r"not ready within 0.5 s \(no model is loaded yet\)"):
            client.wait_ready(0.5)
    assert len(recorder.requests) >= 2


def test_wait_ready_goes_through_refused_connections():
    answers = iter([httpx.ConnectError("refused"), httpx.ConnectError("refused")])

    def transport(request: httpx.Request) -> httpx.Response:
        if (error := next(answers, None)) is not None:
            raise error
        return httpx.Response(200, json={"ready": True, "model_version": "v1"})

    with FSNetClient("http://fsnet.test", transport=httpx.MockTransport(transport)) as client:
        assert client.wait_ready(10).model_version == "v1"


def test_the_async_client_reads_answers_and_problems_alike():
    problem = {"type": "urn:fsnet:problem:invalid", "title": "Invalid input", "status": 422, "detail": "no"}

    def transport(request: httpx.Request) -> httpx.Response:
        if request.url.path == ESTIMATE_PATH:
            return httpx.Response(422, headers={"content-type": PROBLEM_JSON}, json=problem)
        return httpx.Response(200, json={"ready": True, "model_version": "v1"})

    async def session():
        async with AsyncFSNetClient("http://fsnet.test", transport=httpx.MockTransport(transport)) as client:
            assert (await client.wait_ready(5)).model_version == "v1"
            with pytest.raises(ValueError, match="depth_m must be an"):
                await client.estimate(depth(shape=(H,)), INTR)
            with pytest.raises(ClientProblemError) as raised:
                await client.estimate(depth(), INTR, detections=[BOX])
            return raised.value

    error = asyncio.run(session())
    assert (error.status, error.detail, error.problem) == (422, "no", problem)


def test_the_client_calls_routes_the_server_serves():
    paths = json.loads(OPENAPI.read_text())["paths"]
    for path in (ESTIMATE_PATH, LIVE_PATH, READY_PATH, MODEL_PATH, DETECTOR_PATH):
        assert path in paths
