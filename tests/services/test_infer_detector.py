"""``POST /estimate`` without detections: the server's 2D detector over a real uvicorn server, its
metadata endpoint, and its hot reload (a new detector is served, a broken one is refused)."""

from __future__ import annotations

import base64
import shutil
import time

import numpy as np
import pytest
import torch

from fsnet.shared.detection.checkpoint import save_detector
from fsnet.shared.detection.classifier import attach_classifier
from fsnet.shared.detection.config import CropClassifierConfig, DetectorConfig
from fsnet.shared.detection.detector import Detector
from fsnet.shared.detection.model import build_detector
from fsnet.shared.inference.images import decode_color_image, decode_depth_png
from fsnet.shared.messages import (
    REAL275_INTRINSICS,
    PoseEstimate,
    decode_frame,
    decode_pose_estimate,
    encode_frame,
    make_frame,
)
from fsnet.shared.transport import FRAMES_QOS, declare_publisher
from tests.services.test_infer_support import infer_settings, multipart_parts, request_dict, running_server
from tests.services.test_infer_zenoh import Collector, client_session, frame_bytes
from tests.shared.test_inference_support import wait_for, write_checkpoint


def eager_detector(folder, seed: int, input_kind: str = "rgbd", second_stage: bool = False) -> None:
    """An untrained detector made to fire everywhere with boxes of a few strides (its class logits and box
    sides biased up): real network, real post-processing, many scored boxes. Training is tested in
    tests/shared/test_detection.py."""
    config = DetectorConfig(input=input_kind)
    torch.manual_seed(seed)
    model = build_detector(config)
    with torch.no_grad():
        model.head.classification_head.cls_logits.bias.fill_(4.0)
        model.head.regression_head.bbox_reg.bias.fill_(3.0)
    classifier = CropClassifierConfig() if second_stage else None
    if classifier is not None:  # an untrained one: it re-scores every box with its own random opinion
        attach_classifier(model, classifier)
    save_detector(folder, model, config, classifier, run=f"eager{seed}", step=seed)


def without_detections(body: dict, **fields) -> dict:
    return {**{k: v for k, v in body.items() if k != "detections"}, **fields}


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("infer-detector")
    write_checkpoint(tmp / "runs" / "first", 10, seed=0)
    eager_detector(tmp / "detector", seed=1)
    with running_server(infer_settings(tmp, detector=str(tmp / "detector"))) as running:
        yield running, tmp


@pytest.fixture(scope="module")
def client(server):
    with server[0].client() as c:
        yield c


def expected_detections(body: dict, folder, **limits) -> list[tuple]:
    """What the service must find: the detector's answer on the request's own decoded images."""
    intr = REAL275_INTRINSICS
    depth = decode_depth_png(base64.b64decode(body["depth"]["png_base64"]), 0.001, intr.width, intr.height)
    rgb = decode_color_image(base64.b64decode(body["rgb"]["png_base64"]), intr.width, intr.height)
    found = Detector.load(folder).detect(rgb, depth, **limits)
    return [(d.category, list(d.bbox_xyxy), d.score) for d in found]


def test_without_detections_the_detector_finds_the_objects(server, client):
    body = without_detections(request_dict(2, with_rgb=True))
    r = client.post("/estimate", json=body)
    assert r.status_code == 200, r.text
    estimate = PoseEstimate.model_validate_json(r.content)
    want = expected_detections(body, server[1] / "detector", min_score=0.5, max_objects=64)
    assert len(want) > 3, "the eager detector fires in many places"
    got = [(o.category, o.bbox_xyxy, o.score) for o in estimate.objects]
    assert [g[0] for g in got] == [w[0] for w in want]
    for (_, box, score), (_, want_box, want_score) in zip(got, want, strict=True):
        assert box == pytest.approx(want_box, abs=1e-4) and score == pytest.approx(want_score, abs=1e-6)
    assert [o.score for o in estimate.objects] == sorted((o.score for o in estimate.objects), reverse=True)
    assert all(o.score >= 0.5 for o in estimate.objects)
    assert estimate.timing_ms.detect > 0
    assert any(o.error is None for o in estimate.objects), "detected objects are posed"


def test_min_score_and_max_objects_cut_the_detections(server, client):
    body = without_detections(request_dict(2, seed=3, with_rgb=True))
    everything = client.post("/estimate", json={**body, "min_score": 0.0}).json()["objects"]
    cut = client.post("/estimate", json={**body, "min_score": 0.0, "max_objects": 2}).json()["objects"]
    assert [o["bbox_xyxy"] for o in cut] == [o["bbox_xyxy"] for o in everything[:2]]
    threshold = everything[len(everything) // 2]["score"]
    high = client.post("/estimate", json={**body, "min_score": threshold}).json()["objects"]
    assert high == [o for o in everything if o["score"] >= threshold][:len(high)] and len(high) >= 1


def test_nothing_above_min_score_is_an_empty_answer(client):
    r = client.post("/estimate", json=without_detections(request_dict(1, with_rgb=True), min_score=1.0))
    assert r.status_code == 200 and r.json()["objects"] == []


def test_multipart_without_detections_gives_the_same_answer(client):
    body = without_detections(request_dict(2, seed=5, with_rgb=True))
    as_json = client.post("/estimate", json=body).json()["objects"]
    data, files = multipart_parts(body)
    r = client.post("/estimate", data=data, files=files)
    assert r.status_code == 200, r.text
    assert r.json()["objects"] == as_json


def test_a_colour_detector_needs_the_colour_image(client):
    r = client.post("/estimate", json=without_detections(request_dict(1)))
    assert r.status_code == 422 and "reads colour" in r.json()["detail"]


def test_detector_metadata_and_reload(server, client):
    running, tmp = server
    meta = client.get("/v2/models/detector").json()
    assert meta["enabled"] and meta["ready"] and meta["version"] == "eager1-step000001"
    assert meta["input"] == "rgbd" and meta["stages"] == 1 and meta["last_load"]["ok"]
    # A new detector in the folder is served once loaded and run ...
    staged = tmp / "staged"
    eager_detector(staged, seed=2)
    for name in ("model.json", "model.safetensors"):
        shutil.copy(staged / name, tmp / "detector" / name)
    wait_for(lambda: client.get("/v2/models/detector").json()["version"] == "eager2-step000002", timeout_s=20)
    # ... and a broken one is refused, the previous one still serving, the reason in the metadata.
    (tmp / "detector" / "model.safetensors").write_bytes(b"not safetensors")
    wait_for(lambda: client.get("/v2/models/detector").json()["last_load"]["ok"] is False, timeout_s=20)
    meta = client.get("/v2/models/detector").json()
    assert meta["ready"] and meta["version"] == "eager2-step000002"
    assert "unreadable safetensors" in meta["last_load"]["error"]
    r = client.post("/estimate", json=without_detections(request_dict(1, with_rgb=True)))
    assert r.status_code == 200 and r.json()["objects"]


def test_a_two_stage_detector_is_served_with_the_requests_focal_length(tmp_path):
    write_checkpoint(tmp_path / "runs" / "first", 10, seed=0)
    eager_detector(tmp_path / "detector", seed=3, input_kind="depth", second_stage=True)
    settings = infer_settings(tmp_path, detector=str(tmp_path / "detector"))
    with running_server(settings) as running, running.client() as client:
        meta = client.get("/v2/models/detector").json()
        assert meta["ready"] and meta["stages"] == 2
        body = without_detections(request_dict(2, with_rgb=True), min_score=0.2)
        r = client.post("/estimate", json=body)
        assert r.status_code == 200, r.text
    want = expected_detections(body, tmp_path / "detector", fx_px=REAL275_INTRINSICS.fx, min_score=0.2,
                               max_objects=64)
    assert want, "the eager first stage fires everywhere and some boxes pass the untrained second stage"
    got = [(o.category, o.bbox_xyxy, o.score) for o in PoseEstimate.model_validate_json(r.content).objects]
    assert [g[0] for g in got] == [w[0] for w in want]
    for (_, box, score), (_, want_box, want_score) in zip(got, want, strict=True):
        assert box == pytest.approx(want_box, abs=1e-4) and score == pytest.approx(want_score, abs=1e-6)


def test_a_server_without_a_detector_says_so(tmp_path):
    write_checkpoint(tmp_path / "runs" / "first", 10, seed=0)
    (tmp_path / "empty").mkdir()
    with running_server(infer_settings(tmp_path, detector=str(tmp_path / "empty"))) as running, running.client() as c:
        meta = c.get("/v2/models/detector").json()
        assert meta["enabled"] and not meta["ready"]
        r = c.post("/estimate", json=without_detections(request_dict(1, with_rgb=True)))
        assert r.status_code == 422 and "--detector" in r.json()["detail"], r.text


@pytest.mark.parametrize("labelled", [False, True])
def test_streamed_frames_without_labels_or_with_stream_boxes_detector_use_the_detector(tmp_path, labelled):
    write_checkpoint(tmp_path / "runs" / "r", 1, seed=0)
    eager_detector(tmp_path / "detector", seed=1)
    # Frames that carry no annotations (a camera's) always go to the detector; labelled synthetic ones
    # do when --stream-boxes detector says so.
    settings = infer_settings(tmp_path, subscribe="fsnet/frames/**", detector=str(tmp_path / "detector"),
                              stream_boxes="detector" if labelled else "labels")
    payload = frame_bytes(3, n_objects=2) if labelled else encode_frame(unlabelled(decode_frame(frame_bytes(3))))
    with running_server(settings) as server, client_session(server) as session:
        got = Collector()
        sub = session.declare_subscriber("fsnet/poses/render0", got)
        publisher = declare_publisher(session, "fsnet/frames/render0", FRAMES_QOS)
        wait_for(lambda: publisher.matching_status.matching, what="the stream subscription")
        time.sleep(0.3)
        publisher.put(payload)
        wait_for(lambda: len(got.samples) == 1, what="the estimate of the frame")
        estimate = decode_pose_estimate(got.payloads()[0])
        frame = decode_frame(payload)
        want = Detector.load(tmp_path / "detector").detect(frame.rgb, frame.depth_m, min_score=0.5, max_objects=64)
        assert len(want) > 1 and [o.category for o in estimate.objects] == [d.category for d in want]
        assert [o.score for o in estimate.objects] == pytest.approx([d.score for d in want], abs=1e-6)
        assert all(o.instance_id is None for o in estimate.objects) and estimate.source_seq == 3
        sub.undeclare()
        publisher.undeclare()


def unlabelled(frame):
    meta = frame.meta.model_copy(update={"objects": []})
    return make_frame(meta, np.array(frame.rgb), np.array(frame.depth), np.zeros_like(frame.mask))
