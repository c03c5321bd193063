"""Replay buffer: never blocks the producer, drops the oldest and counts, reuses frames, thread-safe."""

from __future__ import annotations

import threading

import numpy as np
import pytest
import torch

from fsnet.shared.data import (
    BatchPrefetcher,
    EmptyReplayBufferError,
    ObjectSample,
    ReplayBuffer,
    ReplayStarvedError,
    SampleConfig,
    SkipReason,
    collate,
)
from fsnet.shared.data.synthetic import table_scene
from fsnet.shared.messages import FrameMeta, Intrinsics, ObjectAnnotation
from fsnet.shared.messages.frame import Frame, make_frame

TINY = Intrinsics(fx=10.0, fy=10.0, cx=3.5, cy=3.5, width=8, height=8)
GUARD_S = 30.0  # liveness guard only: a correct buffer finishes in milliseconds


def tiny_frame(seq: int, visible_pixels: int = 64) -> Frame:
    annotation = ObjectAnnotation(instance_id=1, category="can", mesh_id="test/can",
                                  rotation=np.eye(3).tolist(), translation_m=[0.0, 0.0, 1.0],
                                  size_m=[0.07, 0.15, 0.07],
                                  bbox_xyxy=[0.0, 0.0, 8.0, 8.0], visible_fraction=1.0,
                                  visible_pixels=visible_pixels)
    meta = FrameMeta(source_id="test", seq=seq, stamp_ns=0, intrinsics=TINY, objects=[annotation])
    return make_frame(meta, np.zeros((8, 8, 3), np.uint8), np.ones((8, 8), np.float32),
                      np.ones((8, 8), np.uint8))


def seq_of(frame: Frame, object_index: int, rng: np.random.Generator) -> int:
    """A stand-in extractor returning the frame's sequence number (anything but a SkipReason counts)."""
    return frame.meta.seq


def test_full_buffer_drops_the_oldest_and_counts():
    buffer = ReplayBuffer(10, extract=seq_of)
    for seq in range(25):
        assert buffer.add(tiny_frame(seq))
    stats = buffer.stats()
    assert (stats.frames_added, stats.frames_dropped, stats.frames_dropped_unused, stats.frames_stored) \
        == (25, 15, 15, 10)
    drawn = buffer.sample(200, np.random.default_rng(0))
    assert set(drawn) == set(range(15, 25))  # uniform over exactly the 10 newest
    buffer.add(tiny_frame(25))
    assert buffer.stats().frames_dropped_unused == 15  # the evicted frame 15 had been drawn


def test_frames_without_a_usable_object_are_rejected_and_counted():
    buffer = ReplayBuffer(4, SampleConfig(min_visible_pixels=64), extract=seq_of)
    assert not buffer.add(tiny_frame(0, visible_pixels=10))
    assert buffer.stats().frames_rejected == 1 and len(buffer) == 0


def test_reuse_is_counted_when_training_outpaces_rendering():
    buffer = ReplayBuffer(8, extract=seq_of)
    for seq in range(3):
        buffer.add(tiny_frame(seq))
    buffer.sample(30, np.random.default_rng(1))
    stats = buffer.stats()
    assert (stats.frame_draws, stats.reused_draws, stats.objects_sampled) == (30, 27, 30)
    assert stats.reuse_ratio == pytest.approx(0.9) and stats.draws_per_frame == pytest.approx(10.0)


def test_add_never_waits_for_a_consumer_that_is_inside_extraction():
    entered, release = threading.Event(), threading.Event()

    def slow_extract(frame: Frame, object_index: int, rng: np.random.Generator) -> int:
        entered.set()
        release.wait(GUARD_S)
        return frame.meta.seq

    buffer = ReplayBuffer(16, extract=slow_extract)
    buffer.add(tiny_frame(0))
    consumer = threading.Thread(target=buffer.sample, args=(1, np.random.default_rng(0)))
    consumer.start()
    assert entered.wait(GUARD_S)
    # The consumer is parked inside extraction; 1000 adds must all complete regardless.
    producer = threading.Thread(target=lambda: [buffer.add(tiny_frame(s)) for s in range(1, 1001)])
    producer.start()
    producer.join(GUARD_S)
    done_while_parked = not producer.is_alive()
    release.set()
    consumer.join(GUARD_S)
    assert done_while_parked
    assert buffer.stats().frames_added == 1001 and buffer.stats().frames_dropped == 1001 - 16


def test_concurrent_producer_and_consumer_keep_consistent_counts():
    drawn: list[int] = []
    buffer = ReplayBuffer(50, extract=lambda frame, i, rng: drawn.append(frame.meta.seq) or frame.meta.seq)
    frames = [tiny_frame(seq) for seq in range(3000)]
    buffer.add(frames[0])
    producing, consuming = threading.Event(), threading.Event()
    producing.set()
    batches = []

    def consume() -> None:
        rng = np.random.default_rng(0)
        while producing.is_set():
            batches.append(buffer.sample(8, rng))
            consuming.set()

    consumer = threading.Thread(target=consume)
    consumer.start()
    assert consuming.wait(GUARD_S)
    for frame in frames[1:]:
        buffer.add(frame)
    producing.clear()
    consumer.join(GUARD_S)
    assert not consumer.is_alive()
    stats = buffer.stats()
    assert (stats.frames_added, stats.frames_dropped, stats.frames_stored) == (3000, 2950, 50)
    assert stats.objects_sampled == stats.frame_draws == 8 * len(batches) == len(drawn)
    assert stats.reused_draws == len(drawn) - len(set(drawn))
    assert all(len(b) == 8 for b in batches)


def test_empty_buffer_and_stream_timeout_give_clear_errors():
    buffer = ReplayBuffer(4, extract=seq_of)
    with pytest.raises(EmptyReplayBufferError, match="no frame"):
        buffer.sample(1, np.random.default_rng(0))
    with pytest.raises(TimeoutError, match="0 of the 1 frames"):
        buffer.wait_for_frames(1, timeout_s=0.05)
    producer = threading.Timer(0.05, lambda: [buffer.add(tiny_frame(s)) for s in range(2)])
    producer.start()
    buffer.wait_for_frames(2, timeout_s=GUARD_S)
    producer.join()
    assert len(buffer) == 2


def test_frames_that_never_yield_a_sample_starve_with_counted_skips():
    buffer = ReplayBuffer(4, extract=lambda frame, i, rng: SkipReason.FEW_OBJECT_POINTS)
    buffer.add(tiny_frame(0))
    with pytest.raises(ReplayStarvedError, match="0 of 2 samples"):
        buffer.sample(2, np.random.default_rng(0), max_attempts_per_object=3)
    assert buffer.stats().objects_skipped == {"few_object_points": 6}


def test_default_extraction_gives_training_samples_deterministically():
    camera = Intrinsics(fx=295.5, fy=295.08, cx=161.26, cy=122.06, width=320, height=240)
    frames = [table_scene(camera, np.random.default_rng(seed), n_objects=3, seq=seed) for seed in range(3)]
    batches = []
    for _ in range(2):
        buffer = ReplayBuffer(8, SampleConfig())
        for frame in frames:
            buffer.add(frame)
        batches.append(buffer.sample(6, np.random.default_rng(4)))
    assert all(isinstance(s, ObjectSample) for s in batches[0])
    a, b = collate(batches[0]), collate(batches[1])
    assert all(bool((a[k] == b[k]).all()) for k in a)
    assert a["points"].shape == (6, SampleConfig().crop.n_points, 3)


def test_prefetcher_delivers_the_batches_of_its_seed_and_forwards_errors():
    camera = Intrinsics(fx=295.5, fy=295.08, cx=161.26, cy=122.06, width=320, height=240)
    buffer = ReplayBuffer(8, SampleConfig())
    for seed in range(2):
        buffer.add(table_scene(camera, np.random.default_rng(seed), n_objects=3, seq=seed))
    with BatchPrefetcher(buffer, 4, np.random.default_rng(9), depth=2) as batches:
        prefetched = [batches.next(timeout_s=GUARD_S) for _ in range(3)]
    rng = np.random.default_rng(9)
    direct = [collate(buffer.sample(4, rng)) for _ in range(3)]
    for a, b in zip(prefetched, direct, strict=True):
        assert all(torch.equal(a[k], b[k]) for k in a)
    with BatchPrefetcher(ReplayBuffer(2), 4, np.random.default_rng(0)) as batches:
        with pytest.raises(EmptyReplayBufferError):
            batches.next(timeout_s=GUARD_S)
