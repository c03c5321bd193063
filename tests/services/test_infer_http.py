"""``POST /estimate`` and the operations endpoints over a real uvicorn server on a free port."""

from __future__ import annotations

import base64
import io
import json
import shutil
import threading

import numpy as np
import pytest
from PIL import Image

from fsnet.shared.categories import CATEGORIES
from fsnet.shared.files import write_atomic
from fsnet.shared.geometry.boxes import box_corners_cam
from fsnet.shared.geometry.rotations import is_rotation_matrix, quaternion_xyzw_to_matrix
from fsnet.shared.inference import PROBLEM_JSON, load_checkpoint_model
from fsnet.shared.inference.crop import training_crop
from fsnet.shared.inference.estimator import object_rng
from fsnet.shared.inference.images import decode_depth_png
from fsnet.shared.messages import REAL275_INTRINSICS, PoseEstimate
from fsnet.shared.messages.images import encode_depth_png, mask_png, mask_rle
from fsnet.shared.train.checkpoint import CHECKPOINTS_DIR, LATEST, MODEL_WEIGHTS
from tests.services.test_infer_support import (
    infer_settings,
    multipart_parts,
    request_dict,
    running_server,
    slow_factory,
)
from tests.shared.test_inference_support import tiny_factory, wait_for, write_checkpoint


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("infer")
    write_checkpoint(tmp / "runs" / "first", 10, seed=0)
    with running_server(infer_settings(tmp, max_body_mb=1.5)) as running:
        yield running


@pytest.fixture(scope="module")
def client(server):
    with server.client() as c:
        yield c


def expected_poses(body: dict, checkpoint) -> list[dict]:
    """What the service must answer: the model's output for the training crop of each detection."""
    model = load_checkpoint_model(checkpoint, tiny_factory)
    intr = REAL275_INTRINSICS
    depth = decode_depth_png(base64.b64decode(body["depth"]["png_base64"]), 0.001, intr.width, intr.height)
    crops = [training_crop(depth, intr.matrix(), tuple(d["bbox_xyxy"]), d["category"], model.info,
                           object_rng(0, tuple(d["bbox_xyxy"]), d["category"])) for d in body["detections"]]
    out = model.predict(np.stack(crops), np.array([CATEGORIES.index(d["category"]) for d in body["detections"]]))
    return [{"rotation": out.rotation[i], "translation_m": out.translation_m[i], "size_m": out.size_m[i]}
            for i in range(len(crops))]


def test_json_request_gets_one_pose_per_detection_in_order(server, client):
    body = request_dict(5, with_rgb=True)
    r = client.post("/estimate", json=body)
    assert r.status_code == 200, r.text
    estimate = PoseEstimate.model_validate_json(r.content)
    assert estimate.model_version == "first-step000010"
    assert (estimate.camera_id, estimate.stamp_ns, estimate.frame_id) == ("cam0", body["stamp_ns"],
                                                                          "camera_color_optical_frame")
    assert [o.category for o in estimate.objects] == [d["category"] for d in body["detections"]]
    checkpoint = server.service.checkpoint_path()
    for obj, want in zip(estimate.objects, expected_poses(body, checkpoint), strict=True):
        assert obj.error is None
        R = np.array(obj.rotation)
        assert is_rotation_matrix(R, atol=1e-5)
        np.testing.assert_allclose(R, want["rotation"], atol=1e-5)
        np.testing.assert_allclose(obj.translation_m, want["translation_m"], atol=1e-6)
        np.testing.assert_allclose(obj.size_m, want["size_m"], atol=1e-6)
        np.testing.assert_allclose(quaternion_xyzw_to_matrix(np.array(obj.quaternion_xyzw)), R, atol=1e-5)
        np.testing.assert_allclose(obj.corners_m, box_corners_cam(R, obj.translation_m, obj.size_m), atol=1e-9)
    t = estimate.timing_ms
    assert 0 < t.decode < t.total and t.model > 0


def test_multipart_gives_the_same_answer_as_json(client):
    body = request_dict(3, seed=1, with_rgb=True)
    as_json = client.post("/estimate", json=body).json()
    data, files = multipart_parts(body)
    r = client.post("/estimate", data=data, files=files)
    assert r.status_code == 200, r.text
    assert r.json()["objects"] == as_json["objects"]


def test_a_bad_box_never_fails_the_frame(client):
    body = request_dict(2)
    body["detections"] += [{"category": "mug", "bbox_xyxy": [900, 10, 950, 60]},
                           {"category": "can", "bbox_xyxy": [5, 470, 8, 473]}]
    r = client.post("/estimate", json=body)
    assert r.status_code == 200
    errors = [o["error"] for o in r.json()["objects"]]
    assert errors[:2] == [None, None]
    assert errors[2] == "box lies outside the image" and "too few valid depth points" in errors[3]
    assert all(r.json()["objects"][i]["rotation"] is None for i in (2, 3))


def left_half_mask(bbox_xyxy: list[float]) -> np.ndarray:
    """A 640 x 480 mask of the left half of a box: a crop restricted to it sees other points than the box's."""
    x1, y1, x2, y2 = (int(round(v)) for v in bbox_xyxy)
    mask = np.zeros((480, 640), dtype=bool)
    mask[y1:y2, x1:(x1 + x2) // 2] = True
    return mask


def test_a_mask_restricts_the_crop_to_its_pixels_in_either_encoding(server, client):
    body = request_dict(2, seed=3)
    mask = left_half_mask(body["detections"][0]["bbox_xyxy"])
    unmasked = client.post("/estimate", json=body).json()["objects"]
    depth = decode_depth_png(base64.b64decode(body["depth"]["png_base64"]), 0.001, 640, 480)
    masked_png = base64.b64encode(encode_depth_png(np.where(mask, depth, 0.0))).decode()
    masked_request = body | {"detections": body["detections"][:1], "depth": body["depth"] | {"png_base64": masked_png}}
    want = expected_poses(masked_request, server.service.checkpoint_path())[0]
    answers = []
    for encoded in (mask_rle(mask), mask_png(mask)):
        body["detections"][0]["mask"] = encoded.model_dump(exclude_none=True)
        r = client.post("/estimate", json=body)
        assert r.status_code == 200, r.text
        answers.append(r.json()["objects"])
        data, files = multipart_parts(body)
        assert client.post("/estimate", data=data, files=files).json()["objects"] == answers[-1]
    assert answers[0] == answers[1]
    assert answers[0][1] == unmasked[1], "the other detection has no mask"
    np.testing.assert_allclose(answers[0][0]["translation_m"], want["translation_m"], atol=1e-6)
    assert not np.allclose(answers[0][0]["translation_m"], unmasked[0]["translation_m"], atol=1e-4)


def _masked(mask: dict) -> bytes:
    body = request_dict(1)
    body["detections"][0]["mask"] = mask
    return json.dumps(body).encode()


def png(array: np.ndarray) -> str:
    buf = io.BytesIO()
    Image.fromarray(array).save(buf, format="PNG")
    return base64.b64encode(buf.getvalue()).decode()


def _request(**changes):
    body = request_dict(1)
    for path, value in changes.items():
        target = body
        *parents, leaf = path.split("__")
        for p in parents:
            target = target[p]
        target[leaf] = value
    return json.dumps(body).encode()


ERROR_CASES = {
    "not json": (b"{not json", 400, "not valid JSON"),
    "bad base64": (_request(depth__png_base64="@@@"), 400, "not valid base64"),
    "not an image": (_request(depth__png_base64=base64.b64encode(b"hello").decode()), 400, "not a readable image"),
    "8-bit depth": (_request(depth__png_base64=png(np.zeros((480, 640), np.uint8))), 422, "16-bit"),
    "depth size": (_request(depth__png_base64=png(np.zeros((240, 320), np.uint16))), 422, "intrinsics say 640x480"),
    "rgb size": (_request(rgb={"png_base64": png(np.zeros((10, 10, 3), np.uint8))}), 422, "intrinsics say 640x480"),
    "unknown category": (_request(detections=[{"category": "dog", "bbox_xyxy": [0, 0, 9, 9]}]), 422, "category"),
    "no detections": (_request(detections=[]), 422, "detections is an empty list"),
    "no detector": (_request(detections=None), 422, "runs no 2D detector"),
    "malformed field": (_request(intrinsics__fx=-1), 422, "intrinsics.fx"),
    "schema version": (_request(schema_version=9), 422, "schema_version"),
    "bad camera id": (_request(camera_id="a b"), 422, "camera_id"),
    "too large": (b" " * (2 * 1024 * 1024), 413, "limit"),
    "mask size": (_masked(mask_rle(np.ones((48, 64), bool)).model_dump(exclude_none=True)), 422,
                  "detections[0].mask.rle is 64x48 but the intrinsics say 640x480"),
    "mask runs": (_masked({"rle": {"size": [480, 640], "counts": "PPYo1"}}), 422, "not a valid COCO RLE"),
    "mask png": (_masked({"png_base64": png(np.zeros((480, 640), np.uint16))}), 422, "single-channel 1- or 8-bit"),
    "two masks": (_masked({"rle": {"size": [480, 640], "counts": "0"}, "png_base64": "AA=="}), 422, "exactly one"),
}


@pytest.mark.parametrize("case", ERROR_CASES, ids=list(ERROR_CASES))
def test_every_error_is_a_problem_with_its_status(client, case):
    content, status, text = ERROR_CASES[case]
    r = client.post("/estimate", content=content, headers={"content-type": "application/json"})
    assert r.status_code == status, r.text
    assert r.headers["content-type"] == PROBLEM_JSON
    problem = r.json()
    assert problem["status"] == status and problem["instance"] == "/estimate"
    assert text in problem["detail"] and problem["type"].startswith("urn:fsnet:problem:")


def test_streamed_bodies_over_the_limit_are_refused_while_they_arrive(client):
    chunks = (b" " * 65536 for _ in range(64))  # 4 MiB without a Content-Length
    r = client.post("/estimate", content=chunks, headers={"content-type": "application/json"})
    assert r.status_code == 413 and r.headers["content-type"] == PROBLEM_JSON


@pytest.mark.parametrize("content_type", ["text/plain", "application/x-www-form-urlencoded", ""])
def test_other_content_types_are_415(client, content_type):
    r = client.post("/estimate", content=_request(), headers={"content-type": content_type})
    assert r.status_code == 415 and r.json()["status"] == 415


def test_multipart_errors(client):
    data, files = multipart_parts(request_dict(1, with_rgb=True))
    rgb_only = {"rgb": files["rgb"]}
    cases = [
        ({}, files, 422, "needs a meta part"),
        (data, rgb_only, 422, "needs a depth file part"),
        ({**data, "depth": "not a file"}, rgb_only, 422, "must be file parts"),
        ({"meta": "{"}, files, 400, "not valid JSON"),
        ({**data, "extra": "1"}, files, 422, "unknown multipart parts"),
        (data, {**files, "depth": ("d.png", b"junk", "image/png")}, 400, "not a readable image"),
    ]
    for form, parts, status, text in cases:
        r = client.post("/estimate", data=form, files=parts)
        assert r.status_code == status and text in r.json()["detail"], r.text
        assert r.headers["content-type"] == PROBLEM_JSON
    # A body that is not multipart at all parses as an empty form: nothing of what is needed is there.
    r = client.post("/estimate", content=b"--x\r\nbroken", headers={"content-type": "multipart/form-data; boundary=x"})
    assert r.status_code == 422 and "needs a meta part" in r.json()["detail"]


def test_operations_endpoints(client):
    assert client.get("/v2/health/live").json() == {"live": True}
    ready = client.get("/v2/health/ready")
    assert ready.status_code == 200 and ready.json()["model_version"] == "first-step000010"
    meta = client.get("/v2/models/fsnet").json()
    assert meta["ready"] and meta["versions"] == ["first-step000010"] and meta["preset"] == "tiny-test"
    assert meta["representation"] == "r6d" and meta["categories"] == list(CATEGORIES)
    assert meta["inputs"][0]["shape"] == [-1, meta["n_points"], 3] and meta["last_load"]["ok"]
    assert client.get("/docs").status_code == 200
    assert "/estimate" in client.get("/openapi.json").json()["paths"]
    r = client.get("/no/such/route")
    assert r.status_code == 404 and r.headers["content-type"] == PROBLEM_JSON


def test_metrics_count_what_happened(client):
    client.post("/estimate", json=request_dict(2))
    client.post("/estimate", content=b"{", headers={"content-type": "application/json"})
    text = client.get("/metrics").text
    version = client.get("/v2/health/ready").json()["model_version"]
    for line in ['fsnet_http_request_duration_seconds_count{method="POST",route="/estimate"}',
                 'fsnet_http_responses_total{route="/estimate",status="200"}',
                 'fsnet_http_responses_total{route="/estimate",status="400"}',
                 "fsnet_batch_objects_count", "fsnet_batch_requests_count", "fsnet_queue_depth 0.0",
                 "fsnet_queue_wait_seconds_count",
                 f'fsnet_model_info{{version="{version}"}} 1.0', 'fsnet_objects_total{result="ok"}',
                 "fsnet_poses_published_total", "fsnet_zenoh_rejected_payloads 0.0"]:
        assert line in text, line


def test_not_ready_until_a_checkpoint_appears(tmp_path):
    with running_server(infer_settings(tmp_path), wait_ready=False) as server, server.client() as client:
        r = client.get("/v2/health/ready")
        assert r.status_code == 503 and not r.json()["ready"] and r.headers["retry-after"]
        r = client.post("/estimate", json=request_dict(1))
        assert r.status_code == 503 and r.headers["content-type"] == PROBLEM_JSON
        assert "no model is loaded" in r.json()["detail"] and r.headers["retry-after"]
        assert client.get("/v2/models/fsnet").json()["ready"] is False
        write_checkpoint(tmp_path / "runs" / "late", 3, seed=0)
        wait_for(lambda: client.get("/v2/health/ready").status_code == 200, what="readiness")
        assert client.post("/estimate", json=request_dict(1)).json()["model_version"] == "late-step000003"


def test_hot_reload_under_load_changes_the_version_and_fails_no_request(tmp_path):
    run = tmp_path / "run"
    write_checkpoint(run, 1, seed=0)
    with running_server(infer_settings(tmp_path, checkpoint=run)) as server:
        body, stop, seen, failures = request_dict(2), threading.Event(), [], []
        per_thread: list[list[str]] = [[], [], []]  # each client's answers in its own order

        def hammer(mine: list[str]):
            with server.client() as c:
                while not stop.is_set():
                    r = c.post("/estimate", json=body)
                    version = r.json().get("model_version", r.text)
                    (seen if r.status_code == 200 else failures).append(version)
                    if r.status_code == 200:
                        mine.append(version)

        threads = [threading.Thread(target=hammer, args=(mine,)) for mine in per_thread]
        for t in threads:
            t.start()
        try:
            wait_for(lambda: len(seen) >= 5, what="first answers")
            write_checkpoint(run, 2, seed=1)
            wait_for(lambda: seen and seen[-1] == "run-step000002", what="the new version")
            count = len(seen)
            wait_for(lambda: len(seen) >= count + 5, what="answers after the swap")
            # A broken checkpoint is reported; the service keeps answering with the model it had.
            # Made broken elsewhere, then published: the watcher never sees a moment where step 3 is valid.
            broken = write_checkpoint(tmp_path / "staging", 3, seed=2)
            (broken / MODEL_WEIGHTS).write_bytes(b"not safetensors")
            shutil.copytree(broken, run / CHECKPOINTS_DIR / broken.name)
            write_atomic(run / CHECKPOINTS_DIR / LATEST, broken.name + "\n")
            with server.client() as c:
                wait_for(lambda: c.get("/v2/models/fsnet").json()["last_load"]["ok"] is False, what="failure")
                meta = c.get("/v2/models/fsnet").json()
                assert meta["version"] == "run-step000002" and "safetensors" in meta["last_load"]["error"]
            count = len(seen)
            wait_for(lambda: len(seen) >= count + 5, what="answers after the failed load")
        finally:
            stop.set()
            for t in threads:
                t.join()
    assert failures == [] and "run-step000002" in seen
    for answers in per_thread:  # across threads, answers of either model can interleave; within one, never
        first_new = answers.index("run-step000002") if "run-step000002" in answers else len(answers)
        assert set(answers[:first_new]) <= {"run-step000001"} and set(answers[first_new:]) <= {"run-step000002"}


def test_api_key_guards_estimate_only(tmp_path):
    write_checkpoint(tmp_path / "runs" / "r", 1, seed=0)
    with running_server(infer_settings(tmp_path, api_key="s3cret")) as server, server.client() as client:
        body = request_dict(1)
        for headers in ({}, {"authorization": "Bearer wrong"}, {"authorization": "Basic czNjcmV0"}):
            r = client.post("/estimate", json=body, headers=headers)
            assert r.status_code == 401 and r.headers["www-authenticate"] == "Bearer"
            assert r.headers["content-type"] == PROBLEM_JSON
        assert client.post("/estimate", json=body, headers={"authorization": "Bearer s3cret"}).status_code == 200
        assert client.get("/v2/health/ready").status_code == 200


def test_a_full_queue_answers_503_with_retry_after_and_a_deadline_504(tmp_path):
    write_checkpoint(tmp_path / "runs" / "r", 1, seed=0)
    settings = infer_settings(tmp_path, max_queue=1, max_batch=1, deadline_ms=1500)
    with running_server(settings, factory=slow_factory(0.4)) as server:
        body, results = request_dict(1), []

        def post():
            with server.client() as c:
                r = c.post("/estimate", json=body)
                results.append((r.status_code, r.headers.get("retry-after"), r.headers["content-type"]))

        threads = [threading.Thread(target=post) for _ in range(6)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        statuses = sorted(status for status, _, _ in results)
        assert 200 in statuses and 503 in statuses, statuses
        assert all(ra == "1" and ct == PROBLEM_JSON for status, ra, ct in results if status == 503)
        assert set(statuses) <= {200, 503, 504}
    with running_server(infer_settings(tmp_path, deadline_ms=100), factory=slow_factory(0.4)) as server:
        with server.client() as c:
            r = c.post("/estimate", json=body)
        assert r.status_code == 504 and r.headers["content-type"] == PROBLEM_JSON
        assert "deadline" in r.json()["detail"]
