"""Hostile peers on zenoh (issue 12, findings 1-3, 5 and 8): forged, replayed and misrouted model
announcements, listeners outside loopback, the API key on the fsnet/estimate queryable, error replies
that leave the querier waiting, oversized frames and requests, and the final checkpoint of a trainer
that exits at once. Every test runs a real server and real zenoh sessions on loopback."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import time

import pytest
import zenoh

from fsnet.shared.inference import fsnet_factory
from fsnet.shared.messages import (
    Frame,
    FrameMeta,
    MessageDecodeError,
    ModelAnnouncement,
    decode_frame,
    encode_frame,
    encode_model_announcement,
)
from fsnet.shared.messages.keys import ESTIMATE, model_weights_key, models_key
from fsnet.shared.security import (
    AnnouncementRefused,
    SigningKey,
    VerifyKey,
    generate_keypair,
    sign_announcement,
    verify_announcement,
)
from fsnet.shared.train.checkpoint import MODEL_JSON, MODEL_WEIGHTS
from fsnet.shared.transport import FRAMES_QOS, MODELS_QOS, ZenohSettings, declare_publisher, free_tcp_port, open_session
from tests.hostile.listeners import listening_sockets
from tests.services.test_infer_support import (
    SIGNING_KEY,
    VERIFY_KEY,
    infer_settings,
    request_dict,
    running_server,
)
from tests.services.test_infer_zenoh import frame_bytes
from tests.shared.test_inference_support import wait_for, write_checkpoint

FSNET = [sys.executable, "-m", "fsnet.services"]


def client_session(endpoint: str) -> zenoh.Session:
    return open_session(ZenohSettings(zenoh_mode="client", zenoh_connect=[endpoint]))


def announcements(text: str, result: str) -> float:
    prefix = f'fsnet_model_announcements_total{{result="{result}"}} '
    return next((float(line.removeprefix(prefix)) for line in text.splitlines() if line.startswith(prefix)), 0.0)


@pytest.fixture
def served(tmp_path):
    write_checkpoint(tmp_path / "runs" / "r", 1, seed=0)
    with running_server(infer_settings(tmp_path, api_key="s3cret")) as server:
        yield server


def test_forged_replayed_and_misrouted_announcements_are_refused_before_any_fetch(served, tmp_path):
    """Finding 1: a self-consistent announcement of other weights went live. Now only a signature by the
    trainer's key loads a model; the weights query is never made for a refused announcement."""
    attacker = write_checkpoint(tmp_path / "attacker", 9, seed=7)
    weights, model_json = (attacker / MODEL_WEIGHTS).read_bytes(), (attacker / MODEL_JSON).read_bytes()
    key = model_weights_key("tiny")
    queried = []

    def answer(query: zenoh.Query) -> None:
        queried.append(str(query.key_expr))
        query.reply(key, weights, attachment=model_json)

    def announcement(version: str, created_ns: int, name: str = "tiny") -> ModelAnnouncement:
        return ModelAnnouncement(
            name=name, version=version, step=9, preset="tiny-test", representation="r6d", categories=["mug"],
            sha256=hashlib.sha256(weights).hexdigest(), nbytes=len(weights),
            config_sha256=hashlib.sha256(model_json).hexdigest(), weights_key=model_weights_key(name),
            created_ns=created_ns)

    attacker_key, _ = generate_keypair()
    with client_session(served.zenoh_endpoint) as session, served.client() as http:
        queryable = session.declare_queryable(key, answer)
        publisher = declare_publisher(session, models_key("tiny"), MODELS_QOS, zenoh.Encoding.APPLICATION_JSON)
        wait_for(lambda: publisher.matching_status.matching, what="the announcement subscription")
        forged = {
            "unsigned": announcement("attacker-owned-v1", time.time_ns()),
            "bad_signature": sign_announcement(announcement("attacker-owned-v2", time.time_ns()), attacker_key),
        }
        for version in forged.values():
            publisher.put(encode_model_announcement(version))
        # A genuine signature over altered fields: the signature no longer verifies.
        genuine = sign_announcement(announcement("attacker-owned-v3", time.time_ns()), SIGNING_KEY)
        tampered = json.loads(encode_model_announcement(genuine))
        tampered["step"] = 10
        publisher.put(json.dumps(tampered).encode())
        # Signed, but for another model name, published on this one's key.
        publisher.put(encode_model_announcement(sign_announcement(
            announcement("attacker-owned-v4", time.time_ns(), name="other"), SIGNING_KEY)))
        wait_for(lambda: announcements(http.get("/metrics").text, "bad_signature") == 2
                 and announcements(http.get("/metrics").text, "unsigned") == 1
                 and announcements(http.get("/metrics").text, "wrong_key") == 1, what="four refusals")
        assert queried == [] and http.get("/v2/health/ready").json()["model_version"] == "r-step000001"

        accepted = sign_announcement(announcement("trainer-step000009", time.time_ns()), SIGNING_KEY)
        publisher.put(encode_model_announcement(accepted))
        wait_for(lambda: http.get("/v2/health/ready").json()["model_version"] == "trainer-step000009",
                 what="the signed model")
        older = sign_announcement(announcement("trainer-step000008", accepted.created_ns - 1), SIGNING_KEY)
        publisher.put(encode_model_announcement(older))  # an old, genuinely signed announcement: a rollback
        wait_for(lambda: announcements(http.get("/metrics").text, "replayed") == 1, what="the replay refusal")
        assert http.get("/v2/health/ready").json()["model_version"] == "trainer-step000009"
        assert queried == [key]
        publisher.undeclare()
        queryable.undeclare()


def test_announcements_cannot_name_another_weights_key(served):
    """Finding 1: ``weights_key`` was free (``**`` queried every queryable). It now must be the model's own."""
    body = {"name": "tiny", "version": "v", "step": 1, "preset": "cpu", "representation": "fvr",
            "categories": ["mug"], "sha256": "0" * 64, "nbytes": 1, "config_sha256": "0" * 64,
            "weights_key": "**", "created_ns": 1}
    with client_session(served.zenoh_endpoint) as session:
        publisher = declare_publisher(session, models_key("tiny"), MODELS_QOS, zenoh.Encoding.APPLICATION_JSON)
        wait_for(lambda: publisher.matching_status.matching, what="the announcement subscription")
        before = served.service.reloader.subscriber.stats.rejected_total
        publisher.put(json.dumps(body).encode())
        publisher.put(json.dumps({**body, "weights_key": model_weights_key("tiny"), "version": "v" * 2_000_000}))
        wait_for(lambda: served.service.reloader.subscriber.stats.rejected_total == before + 2,
                 what="both announcements refused by their schema")
        publisher.undeclare()


def test_the_queryable_requires_the_api_key_and_error_replies_end_the_query(served):
    """Findings 3, 5 and 8: the queryable ignored FSNET_API_KEY, an error reply was not final, so the
    querier waited for its whole timeout, and the pixel budget did not apply to queries."""
    body = json.dumps(request_dict(1))
    with client_session(served.zenoh_endpoint) as session:
        wait_for(lambda: any(True for _ in session.get(ESTIMATE, payload=b"{", timeout=2)), what="the queryable")
        for attachment in (None, b"Bearer wrong", b"s3cret"):
            started = time.monotonic()
            (reply,) = list(session.get(ESTIMATE, payload=body, attachment=attachment, timeout=30))
            assert json.loads(reply.err.payload.to_bytes())["status"] == 401
            assert time.monotonic() - started < 5, "the querier waited for its timeout"
        started = time.monotonic()
        (reply,) = list(session.get(ESTIMATE, payload=b"{", attachment=b"Bearer s3cret", timeout=30))
        assert json.loads(reply.err.payload.to_bytes())["status"] == 400 and time.monotonic() - started < 5
        (reply,) = list(session.get(ESTIMATE, payload=body, attachment=b"Bearer s3cret", timeout=30))
        assert reply.ok is not None and json.loads(reply.ok.payload.to_bytes())["objects"][0]["error"] is None
        huge = request_dict(1)
        huge["intrinsics"].update(width=8192, height=8192, cx=4096.0, cy=4096.0)
        (reply,) = list(session.get(ESTIMATE, payload=json.dumps(huge), attachment=b"Bearer s3cret", timeout=30))
        assert json.loads(reply.err.payload.to_bytes())["status"] == 413  # the pixel budget, as over HTTP


def test_oversized_requests_and_frames_are_refused_before_any_work(tmp_path):
    """Finding 5: a 2000-object frame ran as one 48 s batch. Requests and frames above the server's
    FSNET_MAX_OBJECTS are refused before their images are decoded; frames above it are counted."""
    write_checkpoint(tmp_path / "runs" / "r", 1, seed=0)
    settings = infer_settings(tmp_path, subscribe="fsnet/frames/**", max_objects=3)
    with running_server(settings) as server, client_session(server.zenoh_endpoint) as session, \
            server.client() as http:
        big = request_dict(1)
        big["detections"] = big["detections"] * 2000
        started = time.perf_counter()
        r = http.post("/estimate", json=big)
        elapsed_ms = 1e3 * (time.perf_counter() - started)
        print(f"2000-detection request refused in {elapsed_ms:.1f} ms ({r.status_code})")
        assert r.status_code == 422 and "at most" in r.json()["detail"] and elapsed_ms < 200
        r = http.post("/estimate", json=request_dict(4))
        assert r.status_code == 422 and "FSNET_MAX_OBJECTS" in r.json()["detail"]

        publisher = declare_publisher(session, "fsnet/frames/render0", FRAMES_QOS)
        wait_for(lambda: publisher.matching_status.matching, what="the stream subscription")
        counts = server.service.stream.counts
        publisher.put(frame_bytes(0, n_objects=4))
        wait_for(lambda: counts.refused == 1, what="the 4-object frame refused")
        started = time.perf_counter()
        estimated = counts.estimated
        publisher.put(frame_bytes(1, n_objects=2))
        wait_for(lambda: counts.estimated == estimated + 1, what="an honest frame after it")
        print(f"honest frame estimated {1e3 * (time.perf_counter() - started):.1f} ms after the refusal")
        publisher.undeclare()


def test_a_2000_object_frame_is_refused_by_its_schema():
    """Finding 5: the message schema itself bounds a frame's objects (MAX_OBJECTS), whatever the server."""
    frame = decode_frame(frame_bytes(0, n_objects=1))
    # model_construct skips validation: this is what a hostile sender puts on the wire.
    meta = FrameMeta.model_construct(**{**dict(frame.meta), "objects": frame.meta.objects * 2000})
    payload = encode_frame(Frame(meta=meta, rgb=frame.rgb, depth=frame.depth, mask=frame.mask))
    started = time.perf_counter()
    with pytest.raises(MessageDecodeError, match="over the 262144-byte limit"):
        decode_frame(payload)
    elapsed_ms = 1e3 * (time.perf_counter() - started)
    print(f"2000-object frame ({len(payload)} bytes) refused in {elapsed_ms:.1f} ms")
    assert elapsed_ms < 100
    # Under the header limit, the count is checked before a single object is validated.
    meta = FrameMeta.model_construct(**{**dict(frame.meta), "objects": frame.meta.objects * 300})
    payload = encode_frame(Frame(meta=meta, rgb=frame.rgb, depth=frame.depth, mask=frame.mask))
    with pytest.raises(MessageDecodeError, match="300 objects, at most 256"):
        decode_frame(payload)


def _wait_listening(pid: int, timeout_s: float = 60) -> list[tuple[str, int, str]]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        sockets = listening_sockets(pid)
        if sockets:
            time.sleep(1.0)  # every listener of the process, not only the first one up
            return listening_sockets(pid)
        time.sleep(0.2)
    raise AssertionError(f"process {pid} opened no listener in {timeout_s} s")


@pytest.mark.parametrize("command", [
    pytest.param(["serve", "--no-watch"], id="serve"),
    pytest.param(["router"], id="router"),
])
def test_default_commands_listen_on_loopback_only(command, clean_fsnet_env, tmp_path):
    """Finding 2: a default ``fsnet serve`` listened on every interface (zenoh's tcp/[::]:<random>)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("FSNET_")}
    process = subprocess.Popen([*FSNET, *command], cwd=tmp_path, env=env, stdout=subprocess.DEVNULL,
                               stderr=subprocess.PIPE, text=True)
    try:
        sockets = _wait_listening(process.pid)
    finally:
        process.terminate()
        _, err = process.communicate(timeout=30)
    print(f"fsnet {command[0]} listens on {sockets}")
    assert sockets, err[-2000:]
    assert all(host in ("127.0.0.1", "::1") for _, _, host in sockets), sockets


def test_a_default_peer_session_listens_on_loopback_only():
    """Finding 2, for every command that opens a session from default settings (render, train, watch)."""
    with open_session(ZenohSettings()):
        sockets = listening_sockets(os.getpid())
    assert sockets and all(host in ("127.0.0.1", "::1") for _, _, host in sockets), sockets


@pytest.mark.slow
def test_the_final_checkpoint_of_a_trainer_that_exits_at_once_is_served(tmp_path):
    """Finding 8: a trainer that exits right after its last checkpoint took its weights queryable with it,
    and every server stayed one checkpoint behind. It now answers for FSNET_ANNOUNCE_GRACE_S more."""
    from tests.services.test_train_service import SMALL_CAMERA

    data = tmp_path / "data"
    made = subprocess.run([*FSNET, "dataset", "--out", str(data), "--scenes", "1", "--frames-per-scene", "2",
                           "--seed", "5", *SMALL_CAMERA], capture_output=True, text=True, timeout=300,
                          env={**os.environ, "PYOPENGL_PLATFORM": "egl"})
    assert made.returncode == 0, made.stderr[-2000:]
    settings = infer_settings(tmp_path, model_name="fsnet")
    with running_server(settings, factory=fsnet_factory, wait_ready=False) as server, server.client() as http:
        env = {**os.environ, "FSNET_MODEL_SIGNING_KEY": SIGNING_KEY.to_base64()}
        trainer = subprocess.run(
            [*FSNET, "train", "--data", str(data), "--out", str(tmp_path / "final"), "--steps", "2",
             "--batch-size", "2", "--checkpoint-every", "2", "--torch-threads", "1",
             "--zenoh-connect", server.zenoh_endpoint, "--announce-grace-s", "15"],
            capture_output=True, text=True, timeout=300, env=env)
        assert trainer.returncode == 0, trainer.stderr[-2000:]
        wait_for(lambda: http.get("/v2/health/ready").json().get("model_version") == "final-step000002",
                 timeout_s=60, what="the final checkpoint served")
        assert server.service.registry.current.info.sha256 == hashlib.sha256(
            (tmp_path / "final" / "checkpoints" / "step-000002" / MODEL_WEIGHTS).read_bytes()).hexdigest()


def test_the_verify_key_is_checked_at_start_up(tmp_path):
    """A malformed key stops ``fsnet serve`` with one line naming the setting, before anything listens."""
    result = subprocess.run([*FSNET, "serve", "--model-verify-key", "not-a-key", "--port", str(free_tcp_port())],
                            capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert result.returncode == 2 and "model_verify_key" in result.stderr
    assert result.stderr.strip().count("\n") == 0, result.stderr


def test_fsnet_keygen_prints_a_pair_that_signs_and_verifies():
    out = subprocess.run([*FSNET, "keygen"], capture_output=True, text=True, timeout=60, check=True).stdout
    lines = dict(line.split("=", 1) for line in out.split())
    signing, verify = SigningKey.from_base64(lines["FSNET_MODEL_SIGNING_KEY"]), VerifyKey.from_base64(
        lines["FSNET_MODEL_VERIFY_KEY"])
    message = ModelAnnouncement(name="m", version="v", step=0, preset="cpu", representation="fvr",
                                categories=["mug"], sha256="0" * 64, nbytes=0, config_sha256="0" * 64,
                                weights_key=model_weights_key("m"), created_ns=0)
    verify_announcement(sign_announcement(message, signing), verify)
    with pytest.raises(AnnouncementRefused, match="does not verify"):
        verify_announcement(sign_announcement(message, signing), VERIFY_KEY)
