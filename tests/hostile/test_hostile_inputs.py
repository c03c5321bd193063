"""Hostile request content (issue 12, finding 4): values that passed validation and made the crop or the
network fail a whole micro-batch. Intrinsics are now bounded physically, and an object whose crop gives
non-finite points gets its own error while the rest of its request, and its batch-mates, get poses."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fsnet.services.infer.service import InferenceService
from fsnet.shared.inference import InvalidInput, decode_request, parse_estimate_request
from fsnet.shared.inference.crop import training_crop
from tests.services.test_infer_support import infer_settings, request_dict, running_server
from tests.shared.test_inference_support import tiny_factory, write_checkpoint


@pytest.mark.parametrize("field, value", [("fx", 1e-40), ("fy", 0.5), ("fx", 2e5), ("cx", 1e9), ("cy", -1e9)])
def test_unphysical_intrinsics_are_refused_with_the_field_named(field, value):
    body = request_dict(1)
    body["intrinsics"][field] = value
    with pytest.raises(InvalidInput, match=f"intrinsics.{field}|principal point"):
        parse_estimate_request(json.dumps(body))


def test_the_tiny_focal_length_request_is_a_422_and_fails_nobody_else(tmp_path):
    write_checkpoint(tmp_path / "runs" / "r", 1, seed=0)
    with running_server(infer_settings(tmp_path)) as server, server.client() as client:
        bad = request_dict(1)
        bad["intrinsics"]["fx"] = 1e-40
        r = client.post("/estimate", json=bad)
        assert r.status_code == 422 and "intrinsics.fx" in r.json()["detail"]
        assert client.post("/estimate", json=request_dict(2)).status_code == 200


def test_non_finite_crop_points_are_one_objects_error(tmp_path):
    """Defence in depth behind the bounds: whatever makes a crop non-finite stays that object's problem."""
    def crop(depth_m, K, bbox, category, model, rng):
        points = training_crop(depth_m, K, bbox, category, model, rng)
        if category == "bottle" and not isinstance(points, str):
            points = points.copy()
            points[0, 0] = np.inf
        return points

    write_checkpoint(tmp_path / "runs" / "r", 1, seed=0)
    service = InferenceService(infer_settings(tmp_path), tiny_factory, crop=crop)
    service.start()
    try:
        assert service.registry.wait_idle(30) and service.registry.current is not None
        body = request_dict(3)  # mug, bottle, bowl
        estimate, _ = service.estimator.estimate(decode_request(parse_estimate_request(json.dumps(body))))
    finally:
        service.close()
    errors = {o.category: o.error for o in estimate.objects}
    assert errors["bottle"].startswith("the crop gave non-finite points")
    assert errors["mug"] is None and errors["bowl"] is None


def test_a_waiting_request_holds_its_points_not_its_depth_image(tmp_path):
    """Finding 5 (memory): a request waiting for the network kept its decoded depth image (64 MB at
    4096 x 4096) until it was answered; only its cropped points are kept past the crop now."""
    import gc
    import time
    import weakref

    write_checkpoint(tmp_path / "runs" / "r", 1, seed=0)
    service = InferenceService(infer_settings(tmp_path), tiny_factory)
    service.start()
    try:
        assert service.registry.wait_idle(30) and service.registry.current is not None
        frame = decode_request(parse_estimate_request(json.dumps(request_dict(2))))
        depth = weakref.ref(frame.depth_m)
        prepared = service.estimator.prepare(frame, time.monotonic())
        del frame
        gc.collect()
        assert depth() is None and prepared.points.shape[0] == 2
        estimate, _ = service.estimator.finish(prepared, None)  # what is left still makes the answer
        assert estimate.camera_id == prepared.frame.camera_id and len(estimate.objects) == 2
    finally:
        service.close()
