"""Random streams of a render worker: every scene and view draws from its own seeded generator.

A stream is named by ``(master_seed, worker_index)``; scene ``s`` draws from
``SeedSequence([master_seed, worker_index, 1, s])`` and view ``v`` of it from
``SeedSequence([master_seed, worker_index, 2, s, v])``. So:
- the same seed and settings give the same frames, in any order (a dataset run can resume
  at any scene, and a scene never depends on the scenes before it);
- N workers started with one master seed and indices 0..N-1 draw from distinct streams.
The domain tags (1, 2) keep scene and view entropies apart: SeedSequence pads short entropy
lists with zeros, so ``[a, b]`` and ``[a, b, 0]`` would otherwise be the same seed. Every entry
must fit 32 bits: SeedSequence splits a larger int into several words, and ``[2**32 + 5, 2, 1, s]``
would be the view entropy ``[5, 1, 2, 1, s]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_SCENE, _VIEW = 1, 2
_WORD = 2 ** 32


def _check_word(value: int, what: str) -> int:
    if not 0 <= value < _WORD:
        raise ValueError(f"{what} {value} must be in 0..{_WORD - 1}")
    return value


@dataclass(frozen=True)
class FrameSeeds:
    """The random stream of one render worker. Both numbers must be in 0..2**32 - 1."""

    master_seed: int
    worker_index: int = 0

    def __post_init__(self) -> None:
        _check_word(self.master_seed, "seed")
        _check_word(self.worker_index, "worker index")

    def scene_rng(self, scene_index: int) -> np.random.Generator:
        """Generator for the content of scene ``scene_index`` (table, objects, distractors)."""
        return np.random.default_rng(np.random.SeedSequence(
            [self.master_seed, self.worker_index, _SCENE, _check_word(scene_index, "scene index")]))

    def view_rng(self, scene_index: int, view_index: int) -> np.random.Generator:
        """Generator for view ``view_index`` of a scene (camera, lights, sensor noise)."""
        return np.random.default_rng(np.random.SeedSequence(
            [self.master_seed, self.worker_index, _VIEW, _check_word(scene_index, "scene index"),
             _check_word(view_index, "view index")]))


__all__ = ["FrameSeeds"]
