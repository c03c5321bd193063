"""Where training batches come from: a replay buffer fed by zenoh, by a dataset on disk, or both.

Both paths end in the same :class:`~fsnet.shared.data.replay.ReplayBuffer`: live frames are added by the
zenoh callback as they arrive (drop-oldest), dataset frames are added once at start-up (the buffer
is sized to hold them all). The trainer only ever calls :meth:`BatchSource.next_batch`.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable

import numpy as np
import torch

from fsnet.shared.data.collate import collate
from fsnet.shared.data.replay import ReplayBuffer, ReplayStats
from fsnet.shared.messages.frame import Frame, make_frame

log = logging.getLogger(__name__)


def without_rgb(frame: Frame) -> Frame:
    """The same frame with its colour image replaced by a zero-stride view (training reads no colour).

    Keeps a stored dataset frame at depth + mask size (about 1.5 MB instead of 2.4 MB at 640x480).
    """
    rgb = np.broadcast_to(np.zeros((1, 1, 3), np.uint8), frame.rgb.shape)
    return make_frame(frame.meta, rgb, frame.depth, frame.mask)


class BatchSource:
    """Collated batches drawn from a replay buffer."""

    def __init__(self, buffer: ReplayBuffer):
        self.buffer = buffer

    def add_frames(self, frames: Iterable[Frame]) -> int:
        added = 0
        for frame in frames:
            added += self.buffer.add(without_rgb(frame))
        return added

    def wait_ready(self, min_frames: int, timeout_s: float) -> None:
        self.buffer.wait_for_frames(min_frames, timeout_s)

    def next_batch(self, batch_size: int, rng: np.random.Generator) -> dict[str, torch.Tensor]:
        return collate(self.buffer.sample(batch_size, rng), pin_memory=torch.cuda.is_available())

    def stats(self) -> ReplayStats:
        return self.buffer.stats()
