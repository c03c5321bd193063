"""Encode/decode round trips of every message, and malformed payloads."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest

from fsnet.shared.geometry import box_corners_cam, quaternion_xyzw_to_matrix, random_rotations
from fsnet.shared.messages import (
    REAL275_INTRINSICS,
    EstimateRequest,
    FrameMeta,
    Intrinsics,
    MessageDecodeError,
    ModelAnnouncement,
    PoseEstimate,
    TimingMs,
    decode_estimate_meta,
    decode_estimate_request,
    decode_frame,
    decode_model_announcement,
    decode_pose_estimate,
    encode_estimate_request,
    encode_frame,
    encode_model_announcement,
    encode_pose_estimate,
    failed_object_pose,
    make_frame,
    object_pose,
)
from fsnet.shared.messages.envelope import MAGIC, decode_envelope, encode_envelope
from fsnet.shared.messages.keys import frames_key, models_key, poses_key
from fsnet.tools.bench.transport import synthetic_frame
from tests.common import assert_close


def small_meta(**kw) -> FrameMeta:
    intr = Intrinsics(fx=50.0, fy=50.0, cx=7.5, cy=5.5, width=16, height=12)
    return FrameMeta(source_id="r0", seq=3, stamp_ns=123, intrinsics=intr, **kw)


def test_frame_round_trip_float_depth():
    frame = synthetic_frame(seed=7)
    payload = encode_frame(frame)
    back = decode_frame(bytes(payload))
    assert back.meta == frame.meta
    for name in ("rgb", "depth", "mask"):
        a, b = getattr(frame, name), getattr(back, name)
        assert a.dtype == b.dtype and a.shape == b.shape
        assert np.array_equal(a, b)
    assert back.depth_m is back.depth  # float32 metres pass through without a copy


def test_frame_round_trip_uint16_depth_and_scale():
    meta = small_meta(depth_scale_m=0.001)
    depth = np.arange(12 * 16, dtype=np.uint16).reshape(12, 16)
    frame = make_frame(meta, np.zeros((12, 16, 3), np.uint8), depth, np.ones((12, 16), np.uint16))
    back = decode_frame(encode_frame(frame))
    assert back.depth.dtype == np.uint16
    assert_close(back.depth_m, depth * 0.001, atol=1e-6)


def test_decoded_arrays_are_read_only_views():
    payload = bytes(encode_frame(synthetic_frame()))
    frame = decode_frame(payload)
    assert not frame.rgb.flags.writeable
    assert frame.rgb.base is not None  # a view into the payload, not a copy
    with pytest.raises(ValueError):
        frame.depth[0, 0] = 1.0


def test_envelope_alignment_and_big_endian_input():
    arr = np.arange(10, dtype=">f4")
    env = decode_envelope(encode_envelope("test", "{}", {"a": arr, "b": np.zeros((0, 3), np.uint8)}), "test")
    assert env.arrays["a"].dtype == np.dtype("<f4")
    assert np.array_equal(env.arrays["a"], arr)
    assert env.arrays["b"].shape == (0, 3)
    header = json.loads(bytes(encode_envelope("test", "{}", {"a": arr}))[8:].split(b"}]}")[0] + b"}]}")
    assert all(spec["offset"] % 64 == 0 for spec in header["arrays"])


def test_make_frame_checks_arrays_against_meta():
    meta = small_meta()
    ok = dict(rgb=np.zeros((12, 16, 3), np.uint8), depth=np.zeros((12, 16), np.float32),
              mask=np.zeros((12, 16), np.uint8))
    make_frame(meta, **ok)
    with pytest.raises(ValueError, match="rgb"):
        make_frame(meta, **{**ok, "rgb": np.zeros((12, 15, 3), np.uint8)})
    with pytest.raises(ValueError, match="depth_scale_m"):
        make_frame(meta, **{**ok, "depth": np.zeros((12, 16), np.uint16)})
    with pytest.raises(ValueError, match="depth"):
        make_frame(meta, **{**ok, "depth": np.zeros((12, 16), np.float64)})
    with pytest.raises(ValueError, match="mask"):
        make_frame(meta, **{**ok, "mask": np.zeros((12, 16), np.int32)})


@pytest.mark.parametrize("mutate, reason", [
    (lambda b: b[:3], "truncated"),
    (lambda b: b"XXXX" + b[4:], "magic"),
    (lambda b: b[:4] + struct.pack("<I", 10 ** 8) + b[8:], "header_size"),
    (lambda b: b[:8] + b"{not json" + b[17:], "header"),
    (lambda b: b[: len(b) // 2], "truncated"),
    (lambda b: b"", "truncated"),
])
def test_malformed_frame_payloads_raise_decode_error(mutate, reason):
    payload = bytes(encode_frame(synthetic_frame()))
    with pytest.raises(MessageDecodeError) as info:
        decode_frame(mutate(payload))
    assert info.value.reason == reason


def _hand_made_payload(edit) -> bytes:
    """A frame payload assembled here, independently of the encoder, after ``edit(header)``."""
    frame = synthetic_frame()
    arrays = {"rgb": frame.rgb, "depth": frame.depth, "mask": frame.mask}
    data_start = 1 << 16  # far past any header: offsets need no fix-up
    specs, blobs, offset = [], [], data_start
    for name, arr in arrays.items():
        specs.append({"name": name, "dtype": arr.dtype.str, "shape": list(arr.shape), "offset": offset,
                      "nbytes": arr.nbytes})
        blobs.append(arr.tobytes())
        offset += arr.nbytes
    header = {"kind": "frame", "meta": json.loads(frame.meta.model_dump_json()), "arrays": specs}
    edit(header)
    head = json.dumps(header).encode()
    return MAGIC + struct.pack("<I", len(head)) + head + b" " * (data_start - 8 - len(head)) + b"".join(blobs)


def test_hand_made_payload_decodes():
    frame = decode_frame(_hand_made_payload(lambda h: None))
    assert np.array_equal(frame.rgb, synthetic_frame().rgb)


@pytest.mark.parametrize("edit, reason", [
    (lambda h: h.update(kind="pose"), "kind"),
    (lambda h: h["meta"].update(schema_version=2), "schema_version"),
    (lambda h: h["meta"].update(seq=-1), "fields"),
    (lambda h: h["meta"]["objects"][0].update(category="teapot"), "fields"),
    (lambda h: h["arrays"][0].update(dtype="<c16"), "dtype"),
    (lambda h: h["arrays"][0].update(shape=[480, 640, 4]), "shape"),
    (lambda h: h["arrays"][0].update(offset=10 ** 9), "truncated"),
    (lambda h: h["arrays"].pop(2), "arrays"),
])
def test_wrong_header_fields_raise_decode_error(edit, reason):
    with pytest.raises(MessageDecodeError) as info:
        decode_frame(_hand_made_payload(edit))
    assert info.value.reason == reason
    assert str(info.value)  # a readable message for the log


def _pose_estimate() -> PoseEstimate:
    R = random_rotations(1, np.random.default_rng(0))[0]
    ok = object_pose("mug", 0.9, [1, 2, 30, 40], R, np.array([0.1, 0.0, 0.7]), np.array([0.12, 0.09, 0.1]),
                     instance_id=2)
    bad = failed_object_pose("bowl", 0.5, [0, 0, 2, 2], "too few valid depth points in the box (3 < 50)")
    return PoseEstimate(model_version="run-step000100", camera_id="cam0", frame_id="camera_color_optical_frame",
                        stamp_ns=42, source_seq=7, objects=[ok, bad],
                        timing_ms=TimingMs(decode=1.0, model=2.0, total=3.5))


def test_pose_estimate_round_trip_and_derived_fields():
    est = _pose_estimate()
    back = decode_pose_estimate(encode_pose_estimate(est))
    assert back == est
    ok = back.objects[0]
    R = np.asarray(ok.rotation)
    assert_close(quaternion_xyzw_to_matrix(np.asarray(ok.quaternion_xyzw)), R, atol=1e-12)
    assert_close(ok.corners_m, box_corners_cam(R, ok.translation_m, ok.size_m), atol=1e-12)
    assert back.objects[1].rotation is None and "too few" in back.objects[1].error


def test_pose_estimate_json_is_the_documented_http_shape():
    body = json.loads(encode_pose_estimate(_pose_estimate()))
    assert {"model_version", "camera_id", "frame_id", "stamp_ns", "objects", "timing_ms"} <= body.keys()
    obj = body["objects"][0]
    for key in ("category", "score", "bbox_xyxy", "rotation", "quaternion_xyzw", "translation_m", "size_m",
                "corners_m", "error"):
        assert key in obj
    assert len(obj["corners_m"]) == 8 and obj["error"] is None
    assert set(body["timing_ms"]) == {"decode", "detect", "model", "total"}


def test_estimate_request_round_trip_and_defaults():
    req = EstimateRequest.model_validate({
        "intrinsics": REAL275_INTRINSICS.model_dump(), "depth": {"png_base64": "AAAA"},
        "detections": [{"category": "mug", "bbox_xyxy": [1, 2, 3, 4]}]})
    assert req.camera_id == "cam0" and req.depth.scale_m == 0.001 and req.rgb is None
    assert decode_estimate_request(encode_estimate_request(req)) == req


@pytest.mark.parametrize("body, where", [
    ({"detections": []}, "detections"),
    ({"detections": [{"category": "teapot", "bbox_xyxy": [0, 0, 1, 1]}]}, "category"),
    ({"intrinsics": {**REAL275_INTRINSICS.model_dump(), "fx": -1}}, "fx"),
    ({"intrinsics": {**REAL275_INTRINSICS.model_dump(), "cx": 1e6}}, "principal point"),
    ({"schema_version": 3}, "schema_version"),
    ({"surprise": 1}, "surprise"),
])
def test_bad_estimate_requests_name_the_field(body, where):
    base = {"intrinsics": REAL275_INTRINSICS.model_dump(), "depth": {"png_base64": "AAAA"},
            "detections": [{"category": "mug", "bbox_xyxy": [1, 2, 3, 4]}]}
    with pytest.raises(MessageDecodeError, match=where):
        decode_estimate_request(json.dumps({**base, **body}))


def test_the_detections_are_counted_before_any_is_validated():
    base = {"intrinsics": REAL275_INTRINSICS.model_dump(), "depth": {"png_base64": "AAAA"}}
    teapots = [{"category": "teapot"}] * 5  # invalid: refused by their count before their fields
    for decode, body in ((decode_estimate_request, base), (decode_estimate_meta, {"intrinsics": base["intrinsics"]})):
        with pytest.raises(MessageDecodeError, match="has 5 objects; this server takes at most 4") as info:
            decode(json.dumps({**body, "detections": teapots}), max_objects=4)
        assert info.value.reason == "fields"
        with pytest.raises(MessageDecodeError, match="detections.0.category"):
            decode(json.dumps({**body, "detections": teapots}), max_objects=5)
        with pytest.raises(MessageDecodeError, match="not valid JSON") as info:
            decode(b'{"detections": [NaN]}')
        assert info.value.reason == "json"


def test_model_announcement_round_trip_and_errors():
    ann = ModelAnnouncement(name="fsnet", version="demo-step000010", step=10, preset="cpu", representation="fvr",
                            categories=["mug"], sha256="0" * 64, nbytes=1234, config_sha256="1" * 64,
                            weights_key="fsnet/models/fsnet/weights", created_ns=1)
    assert decode_model_announcement(encode_model_announcement(ann)) == ann
    with pytest.raises(MessageDecodeError, match="not valid JSON"):
        decode_model_announcement(b"\xff\xfe")
    with pytest.raises(MessageDecodeError, match="JSON list"):
        decode_model_announcement(b"[]")
    with pytest.raises(MessageDecodeError, match="sha256"):
        decode_model_announcement(encode_model_announcement(ann).replace(b"0" * 64, b"z" * 64))


def test_key_expressions():
    assert frames_key("render-0") == "fsnet/frames/render-0"
    assert poses_key("cam0") == "fsnet/poses/cam0"
    assert models_key("fsnet") == "fsnet/models/fsnet"
    for bad in ("a/b", "*", "", "cam 0", "x?y"):
        with pytest.raises(ValueError, match="key chunk"):
            poses_key(bad)


def test_magic_constant_is_stable():
    # Changing the wire format must be deliberate: old receivers check these bytes.
    assert MAGIC == b"FSN1"
