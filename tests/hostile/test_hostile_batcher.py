"""A hostile load on the inference worker (issue 12, findings 4 and 5): poisoned requests sharing a
batch with honest ones, requests of thousands of objects, requests abandoned or out of time mid-way,
and a queue filled with objects rather than requests.

The worker and its registry are the real ones; the model is a fake :class:`PoseModel` that answers
each object with the mean of its points (so every answer shows whose points it came from), fails
on a poisoned object the way the network failed on the bad requests of the finding, and can hold
each forward pass until the test lets it through.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from fsnet.shared.categories import CATEGORIES
from fsnet.shared.inference import (
    DeadlineExceeded,
    InferenceFailed,
    InferenceMetrics,
    InvalidInput,
    MicroBatcher,
    ModelInfo,
    Overloaded,
    Prediction,
)
from tests.shared.test_inference_batching import categories, loaded_registry, points
from tests.shared.test_inference_support import N_POINTS


class FakeModel:
    """Answers each object with the mean of its points. An object with a NaN point makes it raise
    (the network's forward on non-finite points); one with an infinite point makes it answer one
    row short (caught by check_prediction)."""

    def __init__(self, version: str = "fake-v1"):
        self.info = ModelInfo(version, version.encode().hex().ljust(64, "0"), "test", N_POINTS, "fake", "r6d",
                              tuple(CATEGORIES))
        self.calls: list[int] = []  # objects in each forward pass, in order
        self.entered = 0  # forward passes begun (the last may be held)
        self._permits: int | None = None  # passes allowed to finish; None: all
        self._cond = threading.Condition()

    def predict(self, points_cam_m: np.ndarray, category: np.ndarray) -> Prediction:
        with self._cond:
            self.entered += 1
            self._cond.notify_all()
            assert self._cond.wait_for(lambda: self._permits is None or self._permits > 0, 20)
            if self._permits is not None:
                self._permits -= 1
            self.calls.append(len(category))
        if np.isnan(points_cam_m).any():
            raise ValueError("index -1 is out of bounds for axis 0 with size 0")
        b = len(category)
        centre = points_cam_m.astype(np.float64).mean(axis=1)
        rows = b - 1 if np.isinf(points_cam_m).any() else b
        return Prediction(np.broadcast_to(np.eye(3), (b, 3, 3)).copy(), centre[:rows], np.ones((b, 3)))

    def hold(self) -> None:
        """From now on each forward pass waits for :meth:`allow` (the count so far is forgotten)."""
        with self._cond:
            self._permits, self.entered = 0, 0
            self.calls.clear()

    def allow(self, passes: int | None = None) -> None:
        """Let ``passes`` more forward passes finish (None: every pass from now on)."""
        with self._cond:
            self._permits = None if passes is None else self._permits + passes
            self._cond.notify_all()

    def wait_entered(self, passes: int) -> None:
        with self._cond:
            assert self._cond.wait_for(lambda: self.entered >= passes, 10), f"{self.entered} of {passes} passes"


def poisoned(k: int, seed: int, kind: str) -> np.ndarray:
    p = points(k, seed)
    p[0, 0, 0] = np.nan if kind == "raises" else np.inf
    return p


def expect_means(output, p: np.ndarray) -> None:
    np.testing.assert_allclose(output.prediction.translation_m, p.astype(np.float64).mean(axis=1), atol=1e-9)


def sample(metrics: InferenceMetrics, name: str, **labels: str) -> float:
    return metrics.registry.get_sample_value(name, labels) or 0.0


@pytest.fixture
def fake():
    model = FakeModel()
    registry = loaded_registry(model)
    model.hold()
    yield model, registry
    model.allow()
    registry.close()


def far() -> float:
    return time.monotonic() + 30


@pytest.mark.parametrize("kind", ["raises", "wrong shapes"])
def test_a_poisoned_request_fails_alone_and_every_honest_one_gets_its_poses(fake, kind):
    """Finding 4: one bad request in a micro-batch failed every request of the batch (305 of 413
    honest concurrent requests got 500). Now the batch runs again one request at a time."""
    model, registry = fake
    metrics = InferenceMetrics()
    batcher = MicroBatcher(registry, metrics, max_batch=32, max_wait_s=0.0, max_queue=64)
    try:
        batcher.submit(points(1, 0), categories(1), far())
        model.wait_entered(1)  # the worker is busy: everything below queues up and shares batches
        bad = {7, 20, 33}
        jobs = [poisoned(1 + i % 3, i, kind) if i in bad else points(1 + i % 3, i) for i in range(40)]
        futures = [batcher.submit(p, categories(len(p)), far()) for p in jobs]
        model.allow()
        for i, (p, future) in enumerate(zip(jobs, futures, strict=True)):
            if i in bad:
                with pytest.raises(InferenceFailed, match="the model failed"):
                    future.result(10)
            else:
                expect_means(future.result(10), p)
        assert sample(metrics, "fsnet_isolated_failures_total") == len(bad)
        assert sample(metrics, "fsnet_batch_isolations_total") >= 1
        assert max(model.calls[1:]) == 32  # the honest requests did share batches with the poisoned ones
    finally:
        batcher.close()


def test_a_2000_object_request_is_chunked_and_a_small_one_after_it_is_answered_first(fake):
    """Finding 5: a 2000-object frame ran as one 48 s batch while every other request timed out. Now it
    runs in chunks of max_batch objects, taking turns with the other requests."""
    model, registry = fake
    batcher = MicroBatcher(registry, InferenceMetrics(), max_batch=32, max_wait_s=0.0, max_queue=8,
                           max_queued_objects=4096)
    try:
        big_points = points(2000, 1)
        big = batcher.submit(big_points, categories(2000), far())
        model.wait_entered(1)  # its first chunk is in the network
        small_points = points(1, 2)
        small = batcher.submit(small_points, categories(1), far())
        seen = {}
        small.add_done_callback(lambda _: seen.update(passes=len(model.calls), big_done=big.done()))
        model.allow()
        expect_means(small.result(10), small_points)
        assert seen == {"passes": 2, "big_done": False}  # in the very next batch, long before the big one
        assert small.result().batch_objects == 32  # beside 31 of the big request's objects
        out = big.result(30)
        expect_means(out, big_points)  # every chunk's rows, in order
        assert max(model.calls) == 32 and sum(model.calls) == 2001 and len(model.calls) == 63
        assert out.batch_objects == 2001 and out.model.version == "fake-v1"  # it shared every batch there was
    finally:
        batcher.close()


def test_a_request_past_its_deadline_mid_way_runs_no_more_chunks(fake):
    """Finding 5: a job kept running after its deadline. Now its remaining chunks are dropped."""
    model, registry = fake
    metrics = InferenceMetrics()
    batcher = MicroBatcher(registry, metrics, max_batch=32, max_wait_s=0.0, max_queue=8)
    try:
        deadline = time.monotonic() + 1.0
        job = batcher.submit(points(320, 1), categories(320), deadline)  # 10 chunks
        model.allow(2)
        model.wait_entered(3)  # two chunks ran, the third is in the network
        assert time.monotonic() < deadline, "the machine was too slow to reach the third chunk in time"
        time.sleep(deadline - time.monotonic() + 0.05)
        model.allow()
        with pytest.raises(DeadlineExceeded, match="224 of its 320 objects not run"):
            job.result(10)
        sentinel = batcher.submit(points(1, 2), categories(1), far())
        sentinel.result(10)
        assert model.calls == [32, 32, 32, 1]
        assert sample(metrics, "fsnet_requests_dropped_total", reason="deadline") == 1
        assert sample(metrics, "fsnet_queued_objects") == 0
    finally:
        batcher.close()


def test_cancelled_requests_run_no_more_chunks(fake):
    """Finding 5: work could not be cancelled. A caller that gives up (its future cancelled: a
    client gone, a timeout) stops the request's chunks, whether some of them ran or none."""
    model, registry = fake
    metrics = InferenceMetrics()
    batcher = MicroBatcher(registry, metrics, max_batch=32, max_wait_s=0.0, max_queue=8)
    try:
        running = batcher.submit(points(160, 1), categories(160), far())
        model.wait_entered(1)  # its first chunk is in the network
        queued = batcher.submit(points(160, 2), categories(160), far())
        assert running.cancel() and queued.cancel()
        model.allow()
        batcher.submit(points(1, 3), categories(1), far()).result(10)
        assert model.calls == [32, 1]
        assert sample(metrics, "fsnet_requests_dropped_total", reason="cancelled") == 2
        assert sample(metrics, "fsnet_queued_objects") == 0
    finally:
        batcher.close()


def test_the_queue_bound_counts_objects_and_refuses_at_once(fake):
    """Finding 5: a few giant requests could fill memory. The queue holds at most max_queued_objects
    objects waiting; a request larger than that on its own is invalid (retrying cannot help)."""
    model, registry = fake
    metrics = InferenceMetrics()
    batcher = MicroBatcher(registry, metrics, max_batch=32, max_wait_s=0.0, max_queue=64, max_queued_objects=100)
    try:
        batcher.submit(points(1, 0), categories(1), far())
        model.wait_entered(1)
        accepted = [batcher.submit(points(k, k), categories(k), far()) for k in (60, 40)]
        assert sample(metrics, "fsnet_queued_objects") == 100 and batcher.depth() == 2
        with pytest.raises(Overloaded, match=r"queue is full \(100 objects waiting, at most 100\)"):
            batcher.submit(points(1, 3), categories(1), far())
        giant_points, giant_categories = points(2000, 4), categories(2000)
        t0 = time.perf_counter()
        with pytest.raises(InvalidInput, match="2000 objects in one request"):
            batcher.submit(giant_points, giant_categories, far())
        refused_ms = 1e3 * (time.perf_counter() - t0)
        print(f"a 2000-object request refused by the queue in {refused_ms:.3f} ms")
        assert refused_ms < 100  # the target is 10 ms for the whole request
        model.allow()
        assert [len(f.result(10).prediction) for f in accepted] == [60, 40]
        assert len(batcher.submit(points(100, 5), categories(100), far()).result(10).prediction) == 100
    finally:
        batcher.close()


def test_a_swap_mid_request_lets_the_old_model_finish_it(fake):
    """Finding 5 (chunked requests): a model swap between two chunks of a request must not answer it
    from two models. The old model finishes the request; requests that start later get the new one."""
    model, registry = fake
    batcher = MicroBatcher(registry, InferenceMetrics(), max_batch=32, max_wait_s=0.0, max_queue=8)
    newer = FakeModel("fake-v2")
    try:
        big = batcher.submit(points(320, 1), categories(320), far())
        model.wait_entered(1)
        registry.request_load("newer", lambda: newer)
        assert registry.wait_idle(30) and registry.current is newer
        newer.hold()  # forget its warm-up pass
        newer.allow()
        after = batcher.submit(points(1, 2), categories(1), far())
        model.allow()
        assert big.result(10).model.version == "fake-v1" and sum(model.calls) == 320
        assert after.result(10).model.version == "fake-v2" and newer.calls == [1]
    finally:
        batcher.close()
