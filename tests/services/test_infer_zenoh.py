"""The inference service on zenoh: published poses, the fsnet/estimate queryable, streaming
inference on frames, hot reload from model announcements, and ``fsnet watch``."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import zenoh

from fsnet.shared.messages import (
    REAL275_INTRINSICS,
    FrameMeta,
    ModelAnnouncement,
    ObjectAnnotation,
    PoseEstimate,
    decode_frame,
    decode_pose_estimate,
    encode_frame,
    encode_model_announcement,
    make_frame,
)
from fsnet.shared.messages.keys import ESTIMATE, model_weights_key, models_key
from fsnet.shared.security import sign_announcement
from fsnet.shared.train.checkpoint import MODEL_JSON, MODEL_WEIGHTS
from fsnet.shared.transport import FRAMES_QOS, MODELS_QOS, ZenohSettings, declare_publisher, open_session
from fsnet.tools.bench.serve import synthetic_scene
from tests.services.test_infer_support import SIGNING_KEY, infer_settings, request_dict, running_server, slow_factory
from tests.shared.test_inference_support import wait_for, write_checkpoint


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("infer-zenoh")
    write_checkpoint(tmp / "runs" / "r", 1, seed=0)
    with running_server(infer_settings(tmp)) as running:
        yield running


def client_session(server) -> zenoh.Session:
    return open_session(ZenohSettings(zenoh_connect=[server.zenoh_endpoint]))


class Collector:
    def __init__(self) -> None:
        self.samples: list[zenoh.Sample] = []
        self.lock = threading.Lock()

    def __call__(self, sample: zenoh.Sample) -> None:
        with self.lock:
            self.samples.append(sample)

    def payloads(self) -> list[bytes]:
        with self.lock:
            return [s.payload.to_bytes() for s in self.samples]


def test_every_http_estimate_is_published_byte_for_byte(server):
    got = Collector()
    with client_session(server) as session, server.client() as client:
        sub = session.declare_subscriber("fsnet/poses/**", got)
        bodies = []
        deadline = time.monotonic() + 20
        while not got.samples:  # the first puts may go out before the subscription has propagated
            assert time.monotonic() < deadline
            bodies.append(client.post("/estimate", json=request_dict(2, camera_id="arm_cam")).content)
            time.sleep(0.1)
        body = client.post("/estimate", json=request_dict(3, camera_id="arm_cam")).content
        wait_for(lambda: body in got.payloads(), what="the published pose")
        sample = next(s for s in got.samples if s.payload.to_bytes() == body)
        assert str(sample.key_expr) == "fsnet/poses/arm_cam"
        assert sample.encoding == zenoh.Encoding.APPLICATION_JSON
        assert len(decode_pose_estimate(body).objects) == 3
        sub.undeclare()


def test_the_queryable_answers_like_post_estimate(server):
    body = request_dict(2, camera_id="query_cam")
    with client_session(server) as session, server.client() as client:
        wait_for(lambda: any(True for _ in session.get(ESTIMATE, payload=b"{", timeout=2)), what="the queryable")
        replies = list(session.get(ESTIMATE, payload=json.dumps(body), timeout=20))
        assert len(replies) == 1 and replies[0].ok is not None
        via_zenoh = decode_pose_estimate(replies[0].ok.payload.to_bytes())
        via_http = PoseEstimate.model_validate_json(client.post("/estimate", json=body).content)
        assert [o.model_dump() for o in via_zenoh.objects] == [o.model_dump() for o in via_http.objects]
        for payload, status in ((b"{", 400), (json.dumps({**body, "detections": []}), 422), (None, 400)):
            (reply,) = list(session.get(ESTIMATE, payload=payload, timeout=20))
            assert reply.err is not None
            assert json.loads(reply.err.payload.to_bytes())["status"] == status


def frame_bytes(seq: int, n_objects: int = 2) -> bytearray:
    depth, rgb, detections = synthetic_scene(n_objects, seed=seq)
    intr = REAL275_INTRINSICS
    objects = [ObjectAnnotation(instance_id=i + 1, category=d["category"], mesh_id=f"procedural/{d['category']}/1",
                                rotation=np.eye(3).tolist(), translation_m=[0.0, 0.0, 0.8], size_m=[0.1, 0.1, 0.1],
                                bbox_xyxy=[float(v) for v in d["bbox_xyxy"]], visible_fraction=1.0,
                                visible_pixels=9900)
               for i, d in enumerate(detections)]
    meta = FrameMeta(source_id="render0", seq=seq, stamp_ns=1_000_000 + seq, intrinsics=intr, objects=objects)
    mask = np.zeros((intr.height, intr.width), np.uint8)
    return encode_frame(make_frame(meta, rgb, depth, mask))


def test_streamed_frames_are_estimated_and_the_oldest_dropped_when_behind(tmp_path):
    write_checkpoint(tmp_path / "runs" / "r", 1, seed=0)
    settings = infer_settings(tmp_path, subscribe="fsnet/frames/**", stream_buffer=2)
    with running_server(settings, factory=slow_factory(0.15)) as server, client_session(server) as session:
        got = Collector()
        sub = session.declare_subscriber("fsnet/poses/render0", got)
        publisher = declare_publisher(session, "fsnet/frames/render0", FRAMES_QOS)
        wait_for(lambda: publisher.matching_status.matching, what="the stream subscription")
        time.sleep(0.3)
        frames = 12
        for seq in range(frames):
            publisher.put(frame_bytes(seq))
        counts = server.service.stream.counts
        wait_for(lambda: counts.received == frames and counts.estimated + counts.dropped + counts.busy == frames,
                 what="every frame estimated or dropped")
        assert counts.dropped > 0 and counts.failed == 0
        wait_for(lambda: len(got.samples) == counts.estimated, what="the poses")
        estimates = [decode_pose_estimate(p) for p in got.payloads()]
        seqs = [e.source_seq for e in estimates]
        assert seqs == sorted(seqs) and seqs[-1] == frames - 1  # in order, and the newest always estimated
        assert all(e.stamp_ns == 1_000_000 + e.source_seq and e.camera_id == "render0" for e in estimates)
        assert all(o.error is None and o.instance_id == i + 1 for e in estimates for i, o in enumerate(e.objects))
        with server.client() as client:
            text = client.get("/metrics").text
        assert f'fsnet_stream_frames_total{{outcome="dropped"}} {float(counts.dropped)}' in text
        sub.undeclare()
        publisher.undeclare()


def serve_weights(session: zenoh.Session, key: str, weights: bytes, model_json: bytes) -> zenoh.Queryable:
    """What the trainer does: answer the weights query with the safetensors bytes, model.json attached."""
    return session.declare_queryable(key, lambda q: q.reply(key, weights, attachment=model_json))


def test_announced_models_are_fetched_checked_and_swapped_in(server, tmp_path):
    checkpoint = write_checkpoint(tmp_path / "trainer", 7, seed=5)
    weights, model_json = (checkpoint / MODEL_WEIGHTS).read_bytes(), (checkpoint / MODEL_JSON).read_bytes()
    key = model_weights_key("tiny")

    def announce(version: str, sha256: str) -> ModelAnnouncement:
        return sign_announcement(ModelAnnouncement(
            name="tiny", version=version, step=7, preset="tiny-test", representation="r6d", categories=["mug"],
            sha256=sha256, nbytes=len(weights), config_sha256=hashlib.sha256(model_json).hexdigest(),
            weights_key=key, created_ns=time.time_ns()), SIGNING_KEY)

    with client_session(server) as session, server.client() as client:
        queryable = serve_weights(session, key, weights, model_json)
        publisher = declare_publisher(session, models_key("tiny"), MODELS_QOS, zenoh.Encoding.APPLICATION_JSON)
        wait_for(lambda: publisher.matching_status.matching, what="the announcement subscription")
        publisher.put(encode_model_announcement(announce("tampered", "0" * 64)))
        wait_for(lambda: (client.get("/v2/models/fsnet").json()["last_load"] or {}).get("origin") == key,
                 what="the tampered load attempt")
        meta = client.get("/v2/models/fsnet").json()
        assert not meta["last_load"]["ok"] and "does not match" in meta["last_load"]["error"]
        assert meta["version"] == "r-step000001"
        publisher.put(encode_model_announcement(announce("trainer-step000007", hashlib.sha256(weights).hexdigest())))
        wait_for(lambda: client.get("/v2/health/ready").json()["model_version"] == "trainer-step000007",
                 what="the announced model")
        r = client.post("/estimate", json=request_dict(1))
        assert r.json()["model_version"] == "trainer-step000007"
        assert client.get("/v2/models/fsnet").json()["origin"] == key
        publisher.undeclare()
        queryable.undeclare()


def test_fsnet_watch_shows_the_stream(server):
    watch = subprocess.Popen([sys.executable, "-m", "fsnet.services", "watch", "--duration", "3",
                              "--zenoh-connect", server.zenoh_endpoint],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             env={"COLUMNS": "200", "PATH": ""})
    with server.client() as client:
        version = client.get("/v2/health/ready").json()["model_version"]
        body = request_dict(2, camera_id="watched_cam")
        give_up = time.monotonic() + 60
        while watch.poll() is None and time.monotonic() < give_up:  # all through its run, however slow its start
            client.post("/estimate", json=body)
            time.sleep(0.2)
    out, err = watch.communicate(timeout=60)
    assert watch.returncode == 0, err
    assert "watched_cam" in out and "mug" in out and version in out


def test_streaming_inference_on_frames_from_fsnet_render(tmp_path):
    write_checkpoint(tmp_path / "runs" / "r", 1, seed=0)
    settings = infer_settings(tmp_path, subscribe="fsnet/frames/**", stream_buffer=8)
    frames_seen, poses = Collector(), Collector()
    with running_server(settings) as server, client_session(server) as session:
        session.declare_subscriber("fsnet/frames/render_test", frames_seen)
        session.declare_subscriber("fsnet/poses/render_test", poses)
        render = subprocess.run(
            [sys.executable, "-m", "fsnet.services", "render", "--frames", "3", "--fps", "4", "--source", "render_test",
             "--max-objects", "3", "--zenoh-connect", server.zenoh_endpoint],
            capture_output=True, text=True, timeout=180, env={**os.environ, "PYOPENGL_PLATFORM": "egl"})
        assert render.returncode == 0, render.stderr[-2000:]
        wait_for(lambda: len(poses.samples) == 3, timeout_s=30, what="a pose estimate per rendered frame")
        frames = {f.meta.seq: f.meta for f in map(decode_frame, frames_seen.payloads())}
        for estimate in map(decode_pose_estimate, poses.payloads()):
            meta = frames[estimate.source_seq]
            assert estimate.stamp_ns == meta.stamp_ns and estimate.frame_id == meta.frame_id
            assert [(o.category, o.instance_id) for o in estimate.objects] == [
                (a.category, a.instance_id) for a in meta.objects]
            for obj, annotation in zip(estimate.objects, meta.objects, strict=True):
                assert (obj.error is None) == (obj.translation_m is not None)
                if annotation.bbox_xyxy is None:
                    assert obj.error == "not visible in the frame (no 2D box)"
        assert any(o.error is None for e in map(decode_pose_estimate, poses.payloads()) for o in e.objects)
