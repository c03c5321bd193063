"""The inference worker: micro-batching across requests, bounded queue, deadlines, swaps between
batches, failing models; and the estimator on top of it (order, per-object errors, determinism).
Hostile load on the worker (poisoned, huge, abandoned requests): tests/hostile/test_hostile_batcher.py."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from fsnet.shared.categories import CATEGORIES
from fsnet.shared.inference import (
    DeadlineExceeded,
    Estimator,
    InferenceMetrics,
    MicroBatcher,
    ModelLoadError,
    ModelRegistry,
    NotReady,
    Overloaded,
    load_checkpoint_model,
)
from fsnet.shared.inference.batcher import fit_points
from fsnet.shared.inference.crop import training_crop
from fsnet.shared.inference.estimator import object_rng
from fsnet.shared.inference.inputs import DecodedFrame, ObjectQuery
from fsnet.shared.messages import REAL275_INTRINSICS
from fsnet.tools.bench.serve import synthetic_scene
from tests.shared.test_inference_support import N_POINTS, tiny_factory, write_checkpoint


class GatedModel:
    """A real model whose forward pass waits for ``gate``: lets a test hold the worker mid-batch."""

    def __init__(self, model):
        self.model, self.info = model, model.info
        self.gate, self.entered = threading.Event(), threading.Event()
        self.gate.set()
        self.batches: list[int] = []

    def predict(self, points, category):
        self.entered.set()
        assert self.gate.wait(20)
        self.batches.append(len(category))
        return self.model.predict(points, category)


@pytest.fixture
def model(tmp_path):
    return load_checkpoint_model(write_checkpoint(tmp_path / "run", 1, seed=0), tiny_factory)


def loaded_registry(model) -> ModelRegistry:
    registry = ModelRegistry(InferenceMetrics())
    registry.request_load("test", lambda: model)
    assert registry.wait_idle(30) and registry.current is model, registry.last_event
    return registry


def points(k: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return (rng.normal(0, 0.03, (k, N_POINTS, 3)) + [0.0, 0.0, 0.8]).astype(np.float32)


def categories(k: int) -> np.ndarray:
    return np.arange(k, dtype=np.int64) % len(CATEGORIES)


@pytest.fixture
def gated(model):
    gated = GatedModel(model)
    registry = loaded_registry(gated)
    gated.gate.clear()
    gated.entered.clear()  # forget the warm-up pass
    gated.batches.clear()
    yield gated, registry
    gated.gate.set()
    registry.close()


def far() -> float:
    return time.monotonic() + 30


def test_requests_waiting_together_share_one_batch(gated):
    model, registry = gated
    batcher = MicroBatcher(registry, InferenceMetrics(), max_batch=32, max_wait_s=0.0, max_queue=16)
    try:
        first = batcher.submit(points(1, 0), categories(1), far())
        assert model.entered.wait(10)  # the worker is inside the first batch
        jobs = [(points(2, s), categories(2)) for s in (1, 2, 3)]
        futures = [batcher.submit(p, c, far()) for p, c in jobs]
        model.gate.set()
        outputs = [f.result(10) for f in futures]
        assert first.result(10).batch_objects == 1
        assert model.batches == [1, 6] and all(o.batch_objects == 6 for o in outputs)
        for (p, c), out in zip(jobs, outputs, strict=True):  # each request gets exactly its own rows
            alone = model.model.predict(p, c)
            np.testing.assert_allclose(out.prediction.translation_m, alone.translation_m, atol=1e-6)
            np.testing.assert_allclose(out.prediction.rotation, alone.rotation, atol=1e-6)
    finally:
        batcher.close()


def test_the_worker_waits_only_for_announced_requests(model):
    registry = loaded_registry(model)
    batcher = MicroBatcher(registry, InferenceMetrics(), max_batch=32, max_wait_s=3.0, max_queue=16)
    try:
        alone = batcher.submit(points(1, 0), categories(1), far())
        assert alone.result(10).queue_ms < 1000  # nobody else is coming: it does not sit out the 3 s
        batcher.announce()
        batcher.announce()
        first = batcher.submit(points(1, 1), categories(1), far(), announced=True)
        time.sleep(0.2)  # the worker holds the batch open for the second announced request
        second = batcher.submit(points(2, 2), categories(2), far(), announced=True)
        assert first.result(10).batch_objects == 3 and second.result(10).batch_objects == 3
        assert first.result().queue_ms < 2500  # and closes it as soon as that one has arrived
    finally:
        batcher.close()
        registry.close()


def test_max_batch_holds_and_only_requests_larger_than_a_batch_are_split(gated):
    model, registry = gated
    batcher = MicroBatcher(registry, InferenceMetrics(), max_batch=4, max_wait_s=0.05, max_queue=16)
    try:
        batcher.submit(points(1, 0), categories(1), far())
        assert model.entered.wait(10)
        jobs = [(points(k, k), categories(k)) for k in (3, 3, 5, 1)]
        futures = [batcher.submit(p, c, far()) for p, c in jobs]
        model.gate.set()
        outputs = [f.result(10) for f in futures]
        # 3 + the first object of the 5 (larger than a batch: it fills the room); the second 3 (it fits in
        # a batch, so it waits for the next one whole) + 1; the 5's other 4.
        assert model.batches == [1, 4, 4, 4]
        assert [o.batch_objects for o in outputs] == [4, 4, 8, 4]
        for (p, c), out in zip(jobs, outputs, strict=True):  # the split request's rows come back in order
            np.testing.assert_allclose(out.prediction.translation_m, model.model.predict(p, c).translation_m,
                                       atol=1e-6)
    finally:
        batcher.close()


def test_a_full_queue_refuses_instead_of_growing(gated):
    model, registry = gated
    batcher = MicroBatcher(registry, InferenceMetrics(), max_batch=1, max_wait_s=0.0, max_queue=2)
    try:
        batcher.submit(points(1, 0), categories(1), far())
        assert model.entered.wait(10)
        queued = [batcher.submit(points(1, s), categories(1), far()) for s in (1, 2)]
        assert batcher.depth() == 2
        with pytest.raises(Overloaded, match="queue is full") as refused:
            batcher.submit(points(1, 3), categories(1), far())
        assert refused.value.status == 503 and refused.value.retry_after_s >= 1
        model.gate.set()
        assert all(f.result(10).batch_objects == 1 for f in queued)
    finally:
        batcher.close()


def test_jobs_past_their_deadline_are_answered_without_running(gated):
    model, registry = gated
    batcher = MicroBatcher(registry, InferenceMetrics(), max_batch=8, max_wait_s=0.0, max_queue=8)
    try:
        batcher.submit(points(1, 0), categories(1), far())
        assert model.entered.wait(10)
        late = batcher.submit(points(2, 1), categories(2), time.monotonic() + 0.05)
        time.sleep(0.1)
        model.gate.set()
        with pytest.raises(DeadlineExceeded):
            late.result(10)
        assert model.batches == [1]
    finally:
        batcher.close()


def test_a_swap_takes_effect_between_batches(gated, tmp_path):
    model, registry = gated
    batcher = MicroBatcher(registry, InferenceMetrics(), max_batch=8, max_wait_s=0.0, max_queue=8)
    newer = load_checkpoint_model(write_checkpoint(tmp_path / "run", 2, seed=1), tiny_factory)
    try:
        running = batcher.submit(points(1, 0), categories(1), far())
        assert model.entered.wait(10)
        registry.request_load("newer", lambda: newer)
        assert registry.wait_idle(30) and registry.current is newer
        after = batcher.submit(points(1, 0), categories(1), far())
        model.gate.set()
        assert running.result(10).model.version == "run-step000001"
        assert after.result(10).model.version == "run-step000002"
    finally:
        batcher.close()


def test_a_model_that_fails_to_load_or_to_run_is_reported_and_the_old_one_stays(model):
    registry = loaded_registry(model)
    metrics = registry._metrics

    def broken():
        raise ModelLoadError("weights are not valid safetensors")

    class WrongShapes:
        info = model.info.__class__(**{**vars(model.info), "version": "wrong", "sha256": "1" * 64})

        def predict(self, points, category):
            good = model.predict(points, category)
            return good.__class__(good.rotation, good.translation_m[:, :2], good.size_m)

    try:
        for candidate, reason in ((broken, "not valid safetensors"), (WrongShapes, "shape")):
            registry.request_load("candidate", candidate)
            assert registry.wait_idle(30)
            assert registry.current is model
            event = registry.last_event
            assert not event.ok and reason in event.error and event.origin == "candidate"
        assert metrics.reloads.labels(result="failed")._value.get() == 2
    finally:
        registry.close()


def test_fit_points_resamples_to_the_model_point_count():
    p = points(2, 0)
    rng = np.random.default_rng(0)
    assert fit_points(p, N_POINTS, rng) is p
    for n in (16, 100):
        out = fit_points(p, n, rng)
        assert out.shape == (2, n, 3) and all(np.isin(out[i], p[i]).all() for i in range(2))


def scene_frame(n_objects: int, extra: list[ObjectQuery]) -> DecodedFrame:
    depth, _, detections = synthetic_scene(n_objects)
    objects = [ObjectQuery(d["category"], d["score"], tuple(d["bbox_xyxy"])) for d in detections] + extra
    return DecodedFrame("cam0", "optical", 42, None, REAL275_INTRINSICS, depth, objects, 1.0)


def test_estimator_answers_every_detection_in_order(model):
    registry = loaded_registry(model)
    metrics = registry._metrics
    batcher = MicroBatcher(registry, metrics)
    published = []
    estimator = Estimator(registry, batcher, training_crop, metrics, deadline_s=10,
                          publish=lambda e, p: published.append(p))
    bad = [ObjectQuery("mug", 0.5, (700.0, 10.0, 760.0, 50.0)), ObjectQuery("can", 0.5, (10.0, 10.0, 10.0, 50.0)),
           ObjectQuery("bowl", 0.5, (5.0, 400.0, 8.0, 403.0))]  # outside, empty, 9 pixels
    try:
        frame = scene_frame(3, bad)
        estimate, payload = estimator.estimate(frame)
        assert published == [payload]
        assert [o.category for o in estimate.objects] == [o.category for o in frame.objects]
        assert [o.error for o in estimate.objects] == [
            None, None, None, "box lies outside the image", "empty box (needs x2 > x1 and y2 > y1)",
            "too few valid depth points in the box and 3D window"]
        # The poses are the model's answer for the training crop's points, each object sampled with its own
        # generator (seeded from the estimator's seed, its box and its category).
        crops = [training_crop(frame.depth_m, REAL275_INTRINSICS.matrix(), o.bbox_xyxy, o.category, model.info,
                               object_rng(0, o.bbox_xyxy, o.category)) for o in frame.objects[:3]]
        expected = model.predict(np.stack(crops), np.array([CATEGORIES.index(o.category) for o in frame.objects[:3]]))
        got = np.array([o.translation_m for o in estimate.objects[:3]])
        np.testing.assert_allclose(got, expected.translation_m, atol=1e-6)
        assert estimate.model_version == model.info.version and estimate.stamp_ns == 42
        again, _ = estimator.estimate(frame)
        assert [o.model_dump() for o in again.objects] == [o.model_dump() for o in estimate.objects]
    finally:
        batcher.close()
        registry.close()


def test_without_a_model_the_estimator_is_not_ready():
    registry = ModelRegistry(InferenceMetrics())
    batcher = MicroBatcher(registry, registry._metrics)
    try:
        estimator = Estimator(registry, batcher, training_crop, registry._metrics, deadline_s=1)
        with pytest.raises(NotReady, match="no model is loaded"):
            estimator.estimate(scene_frame(1, []))
    finally:
        batcher.close()
        registry.close()
