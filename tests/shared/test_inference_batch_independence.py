"""An object's pose is a function of the object alone: the same alone, among other objects, in any order and
in any micro-batch of concurrent requests (per-object crop draws, shared/inference/estimator.py; per-object
network draws, shared/model/draws.py), with test-time averaging on and off. The real shipped model runs."""

from __future__ import annotations

import functools
import random
import threading

import numpy as np
import pytest

from fsnet.shared.default_model import DEFAULT_MODEL_DIR
from fsnet.shared.inference import Estimator, InferenceMetrics, MicroBatcher, fsnet_factory, load_checkpoint_model
from fsnet.shared.inference.crop import training_crop
from fsnet.shared.inference.inputs import DecodedFrame, ObjectQuery
from fsnet.shared.messages import REAL275_INTRINSICS
from fsnet.tools.bench.serve import synthetic_scene
from tests.shared.test_inference_batching import loaded_registry

N_OBJECTS = 5


class CountingModel:
    """The real model, recording the size of every batch it runs."""

    def __init__(self, model):
        self.model, self.info, self.batches = model, model.info, []

    def predict(self, points, category):
        self.batches.append(len(category))
        return self.model.predict(points, category)


def frame_of(depth: np.ndarray, objects: list[ObjectQuery]) -> DecodedFrame:
    return DecodedFrame("cam0", "optical", 7, None, REAL275_INTRINSICS, depth, objects, 1.0)


def pose_of(obj) -> tuple[np.ndarray, np.ndarray]:
    return np.asarray(obj.rotation), np.asarray(obj.translation_m)


@pytest.mark.slow
@pytest.mark.parametrize("draws_per_object", [1, 4])
def test_an_objects_pose_does_not_depend_on_its_batch(draws_per_object):
    factory = functools.partial(fsnet_factory, draws_per_object=draws_per_object)
    model = CountingModel(load_checkpoint_model(DEFAULT_MODEL_DIR, factory))
    registry = loaded_registry(model)
    batcher = MicroBatcher(registry, registry._metrics, max_batch=64, max_wait_s=0.02)
    estimator = Estimator(registry, batcher, training_crop, InferenceMetrics(), deadline_s=60)
    depth, _, detections = synthetic_scene(N_OBJECTS)
    objects = [ObjectQuery(d["category"], d["score"], tuple(d["bbox_xyxy"])) for d in detections]
    try:
        alone = [pose_of(estimator.estimate(frame_of(depth, [o]))[0].objects[0]) for o in objects]
        model.batches.clear()
        results: list[tuple[list[int], object]] = []
        failures: list[BaseException] = []

        def client(seed: int) -> None:
            rng = random.Random(seed)
            try:
                for _ in range(3):
                    order = rng.sample(range(N_OBJECTS), rng.randint(2, N_OBJECTS))
                    estimate, _ = estimator.estimate(frame_of(depth, [objects[i] for i in order]))
                    results.append((order, estimate))
            except BaseException as e:  # noqa: BLE001  # reported below, with the thread's cause
                failures.append(e)

        threads = [threading.Thread(target=client, args=(s,)) for s in range(6)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(120)
        assert not failures, failures
        assert len(results) == 18
        assert max(model.batches) > N_OBJECTS  # requests really shared batches
        for order, estimate in results:
            for position, i in enumerate(order):
                rotation, translation = pose_of(estimate.objects[position])
                np.testing.assert_allclose(rotation, alone[i][0], atol=1e-4, err_msg=f"object {i} in {order}")
                np.testing.assert_allclose(translation, alone[i][1], atol=1e-5, err_msg=f"object {i} in {order}")
    finally:
        batcher.close()
        registry.close()


@pytest.mark.slow
def test_averaging_changes_the_answer_and_k1_is_the_plain_forward():
    """K = 1 is the network's own eval-mode output; K = 8 averages eight different draws into another pose."""
    import torch

    plain = load_checkpoint_model(DEFAULT_MODEL_DIR, fsnet_factory)
    averaged = load_checkpoint_model(DEFAULT_MODEL_DIR, functools.partial(fsnet_factory, draws_per_object=8))
    depth, _, detections = synthetic_scene(N_OBJECTS)
    rng = np.random.default_rng(0)
    points = np.stack([training_crop(depth, REAL275_INTRINSICS.matrix(), tuple(d["bbox_xyxy"]), d["category"],
                                     plain.info, rng) for d in detections])
    category = np.array([plain.info.categories.index(d["category"]) for d in detections])
    with torch.inference_mode():
        out = plain.module(torch.from_numpy(points.astype(np.float32)), torch.from_numpy(category))
    first, eight = plain.predict(points, category), averaged.predict(points, category)
    np.testing.assert_allclose(first.rotation, out.rotation.double().numpy(), atol=1e-12)
    assert np.abs(eight.rotation - first.rotation).max() > 1e-4
    np.testing.assert_allclose(np.einsum("bij,bkj->bik", eight.rotation, eight.rotation), np.eye(3)[None].repeat(5, 0),
                               atol=1e-5)
