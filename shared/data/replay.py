"""A bounded replay buffer of frames between a zenoh callback (producer) and the trainer (consumer).

Design:
- The buffer stores whole decoded frames, not pre-extracted samples. ``add`` does O(1) work plus a
  metadata check (which objects may give a sample) inside a critical section of a few
  microseconds; it never waits for space (the oldest frame is dropped and counted) and never waits
  for the trainer, because nothing slow ever runs under the lock.
- ``sample`` draws a stored frame uniformly, then one of its eligible objects uniformly, and
  extracts the sample on the caller's thread, outside the lock. A frame drawn again gets a new box
  jitter and a new point sampling, so reuse is itself augmentation, and training speed is not tied
  to render speed: the trainer keeps drawing from what is stored.
- Memory: a 640x480 frame is about 2.4 MB (rgb 0.9, float32 depth 1.2, mask 0.3); the buffer keeps
  whatever the frame references, so ``capacity_frames`` bounds memory.

Counters (see :class:`ReplayStats`): frames added, rejected (no eligible object), dropped
(evicted by newer frames) and dropped before ever being drawn; frame draws and how many of them hit
a frame drawn before; objects sampled and objects skipped by reason.
"""

from __future__ import annotations

import threading
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from fsnet.shared.data.samples import ObjectSample, SampleConfig, eligible_objects, object_sample
from fsnet.shared.data.skips import SkipReason
from fsnet.shared.messages.frame import Frame

#: Turns (frame, index into ``frame.meta.objects``, rng) into a sample or a skip reason.
Extractor = Callable[[Frame, int, np.random.Generator], ObjectSample | SkipReason]


class EmptyReplayBufferError(RuntimeError):
    """Raised by ``sample`` when no frame is stored yet."""


class ReplayStarvedError(RuntimeError):
    """Raised by ``sample`` when the stored frames keep yielding no usable object."""


@dataclass(frozen=True)
class ReplayStats:
    """A consistent snapshot of the buffer's counters.

    Attributes:
        capacity_frames: most frames stored at once.
        frames_stored: frames stored now.
        frames_added: frames accepted by ``add``.
        frames_rejected: frames refused by ``add`` because no object may give a sample.
        frames_dropped: stored frames evicted by newer ones (drop-oldest).
        frames_dropped_unused: evicted frames that were never drawn (render outpaces training).
        frame_draws: frames drawn by ``sample`` (one per object attempt).
        reused_draws: draws that hit a frame drawn before.
        objects_sampled: samples returned.
        objects_skipped: skipped object attempts by :class:`SkipReason` value.
    """

    capacity_frames: int
    frames_stored: int
    frames_added: int
    frames_rejected: int
    frames_dropped: int
    frames_dropped_unused: int
    frame_draws: int
    reused_draws: int
    objects_sampled: int
    objects_skipped: Mapping[str, int]

    @property
    def reuse_ratio(self) -> float:
        """Fraction of draws that reused a frame, in [0, 1]; 0 before any draw."""
        return self.reused_draws / self.frame_draws if self.frame_draws else 0.0

    @property
    def draws_per_frame(self) -> float:
        """Mean number of draws per distinct frame drawn; 0 before any draw."""
        distinct = self.frame_draws - self.reused_draws
        return self.frame_draws / distinct if distinct else 0.0


@dataclass
class _Entry:
    frame: Frame
    eligible: tuple[int, ...]
    draws: int = 0


class ReplayBuffer:
    """Thread-safe bounded store of frames: ``add`` from any thread, ``sample`` from the trainer.

    Args:
        capacity_frames: most frames kept; the oldest is dropped when a new one arrives.
        config: sample parameters for the default extractor and the eligibility check in ``add``.
        extract: how a sample is made; default :func:`fsnet.shared.data.samples.object_sample`.
    """

    def __init__(self, capacity_frames: int, config: SampleConfig | None = None, *,
                 extract: Extractor | None = None) -> None:
        if capacity_frames < 1:
            raise ValueError(f"capacity_frames must be >= 1, got {capacity_frames}")
        self._config = config if config is not None else SampleConfig()
        self._extract = extract if extract is not None else self._default_extract
        self._capacity = capacity_frames
        self._slots: list[_Entry | None] = [None] * capacity_frames
        self._head = 0  # slot the next frame goes to
        self._size = 0
        self._lock = threading.Lock()
        self._grown = threading.Condition(self._lock)
        self._added = self._rejected = self._dropped = self._dropped_unused = 0
        self._draws = self._reused = self._sampled = 0
        self._skipped: Counter[str] = Counter()

    def __len__(self) -> int:
        with self._lock:
            return self._size

    def add(self, frame: Frame) -> bool:
        """Store a frame, evicting the oldest when full; never waits. False when it is rejected.

        The frame's arrays must stay valid after the caller returns (decode from bytes the buffer
        may keep, not from a receive buffer the transport reuses).
        """
        eligible = eligible_objects(frame.meta, self._config)
        with self._lock:
            if not eligible:
                self._rejected += 1
                return False
            evicted = self._slots[self._head]
            if evicted is not None:
                self._dropped += 1
                self._dropped_unused += int(evicted.draws == 0)
            self._slots[self._head] = _Entry(frame, eligible)
            self._head = (self._head + 1) % self._capacity
            self._size = min(self._size + 1, self._capacity)
            self._added += 1
            self._grown.notify_all()
        return True

    def wait_for_frames(self, n_frames: int, timeout_s: float) -> None:
        """Block the calling (trainer) thread until ``n_frames`` are stored.

        Raises:
            TimeoutError: when fewer are stored after ``timeout_s`` seconds.
        """
        n_frames = min(n_frames, self._capacity)
        with self._grown:
            if not self._grown.wait_for(lambda: self._size >= n_frames, timeout=timeout_s):
                raise TimeoutError(f"replay buffer holds {self._size} of the {n_frames} frames needed after "
                                   f"{timeout_s:g} s: is a frame source running and reachable?")

    def sample(self, batch_objects: int, rng: np.random.Generator,
               max_attempts_per_object: int = 20) -> list[ObjectSample]:
        """Draw ``batch_objects`` samples from the stored frames (frames are reused).

        Args:
            batch_objects: samples to return (>= 1).
            rng: randomness for the frame and object draws and for the extraction.
            max_attempts_per_object: give up after ``batch_objects * max_attempts_per_object``
                draws that yield no usable object.
        Raises:
            EmptyReplayBufferError: when no frame is stored.
            ReplayStarvedError: when the attempts run out.
        """
        if batch_objects < 1:
            raise ValueError(f"batch_objects must be >= 1, got {batch_objects}")
        samples: list[ObjectSample] = []
        attempts = batch_objects * max_attempts_per_object
        while len(samples) < batch_objects:
            if attempts == 0:
                raise ReplayStarvedError(f"got {len(samples)} of {batch_objects} samples after "
                                         f"{batch_objects * max_attempts_per_object} draws; skips so far: "
                                         f"{dict(self.stats().objects_skipped)}")
            attempts -= 1
            frame, object_index = self._draw(rng)
            result = self._extract(frame, object_index, rng)
            with self._lock:
                if isinstance(result, SkipReason):
                    self._skipped[result] += 1
                else:
                    self._sampled += 1
            if not isinstance(result, SkipReason):
                samples.append(result)
        return samples

    def stats(self) -> ReplayStats:
        """A consistent snapshot of the counters."""
        with self._lock:
            return ReplayStats(capacity_frames=self._capacity, frames_stored=self._size,
                               frames_added=self._added, frames_rejected=self._rejected,
                               frames_dropped=self._dropped, frames_dropped_unused=self._dropped_unused,
                               frame_draws=self._draws, reused_draws=self._reused,
                               objects_sampled=self._sampled, objects_skipped=dict(self._skipped))

    def _draw(self, rng: np.random.Generator) -> tuple[Frame, int]:
        with self._lock:
            if self._size == 0:
                raise EmptyReplayBufferError("the replay buffer holds no frame yet; "
                                             "call wait_for_frames first")
            oldest = (self._head - self._size) % self._capacity
            entry = self._slots[(oldest + int(rng.integers(self._size))) % self._capacity]
            assert entry is not None  # every slot from oldest to head is filled
            self._draws += 1
            self._reused += entry.draws > 0
            entry.draws += 1
            return entry.frame, entry.eligible[int(rng.integers(len(entry.eligible)))]

    def _default_extract(self, frame: Frame, object_index: int, rng: np.random.Generator
                         ) -> ObjectSample | SkipReason:
        return object_sample(frame, frame.meta.objects[object_index], self._config, rng)
