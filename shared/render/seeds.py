"""Random streams of a render worker: every scene and view draws from its own seeded generator.

A stream is named by ``(master_seed, worker_index)``; scene ``s`` draws from
``SeedSequence([master_seed, worker_index, 1, s])`` and view ``v`` of it from
``SeedSequence([master_seed, worker_index, 2, s, v])``. So:
- the same seed and settings give the same frames, in any order (a dataset run can resume
  at any scene, and a scene never depends on the scenes before it);
- N workers started with one master seed and indices 0..N-1 draw from distinct streams.
The domain tags (1, 2) keep scene and view entropies apart: SeedSequence pads short entropy
lists with zeros, so ``[a, b]`` and ``[a, b, 0]`` would otherwise be the same seed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_SCENE, _VIEW = 1, 2


@dataclass(frozen=True)
class FrameSeeds:
    """The random stream of one render worker. Both numbers must be >= 0."""

    master_seed: int
    worker_index: int = 0

    def __post_init__(self) -> None:
        if self.master_seed < 0 or self.worker_index < 0:
            raise ValueError(f"seed {self.master_seed} and worker index {self.worker_index} must be >= 0")

    def scene_rng(self, scene_index: int) -> np.random.Generator:
        """Generator for the content of scene ``scene_index`` (table, objects, distractors)."""
        return np.random.default_rng(np.random.SeedSequence(
            [self.master_seed, self.worker_index, _SCENE, scene_index]))

    def view_rng(self, scene_index: int, view_index: int) -> np.random.Generator:
        """Generator for view ``view_index`` of a scene (camera, lights, sensor noise)."""
        return np.random.default_rng(np.random.SeedSequence(
            [self.master_seed, self.worker_index, _VIEW, scene_index, view_index]))


__all__ = ["FrameSeeds"]
