"""The random draws of one FS-Net forward pass, as explicit tensors.

FS-Net is random twice per pass: each 3DGC pooling keeps a random subset of the points, and the pose
heads take a random order of the points the segmentation marks. Passing the draws in, instead of drawing
them inside, is what makes an answer a function of its object alone, and what lets test-time averaging
run several draws of one object in one batch.

CONVENTIONS
- ``pool``: one (B, N_l) float32 tensor per pooling, N_0 = N and N_1 = N // pool_rate: a pooling keeps
  the ``N_l // pool_rate`` points of smallest draw.
- ``select``: (B, N) float32 in [0, 1): the points marked object are taken in order of decreasing draw.
- Equal draws (float32 draws tie about once in 30 rows of 1028) rank the lower index first, in torch (a
  stable sort) and in an exported ONNX graph (``TopK``) alike.
- Training draws every row afresh (:func:`random_draws`). Evaluation gives every object the same rows,
  drawn from a seed (:func:`seeded_draws`): the crop already samples an object's points in random order,
  so fixed positions are a random subset of its points, and its pose depends on nothing else in its batch.
  Test-time averaging runs K seeds per object (:func:`averaging_draws`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class Draws:
    """The draws of a batch of B objects; see the module CONVENTIONS."""

    pool: tuple[torch.Tensor, ...]
    select: torch.Tensor



def pool_sizes(n_points: int, pool_rate: int) -> tuple[int, int]:
    """Points at each of the two poolings of an ``n_points`` input."""
    return n_points, n_points // pool_rate


def random_draws(batch: int, n_points: int, pool_rate: int, device: torch.device | str,
                 generator: torch.Generator | None = None) -> Draws:
    """Fresh draws for every object (training); ``generator=None`` uses the global RNG."""
    def uniform(n: int) -> torch.Tensor:
        return torch.rand(batch, n, generator=generator, device=device)

    return Draws(tuple(uniform(n) for n in pool_sizes(n_points, pool_rate)), uniform(n_points))


def seeded_draws(seeds: Sequence[int], n_points: int, pool_rate: int, device: torch.device | str) -> Draws:
    """One row of draws per seed, each the same on every device and in every batch."""
    def row(seed: int) -> list[torch.Tensor]:
        generator = torch.Generator().manual_seed(seed)
        return [torch.rand(n, generator=generator) for n in (*pool_sizes(n_points, pool_rate), n_points)]

    rows = [row(s) for s in seeds]
    columns = [torch.stack(parts).to(device) for parts in zip(*rows, strict=True)]
    return Draws(tuple(columns[:-1]), columns[-1])


def tiled(draws: Draws, times: int) -> Draws:
    """The rows of ``draws`` repeated ``times`` over: [d0, d1, d0, d1, ...] for ``times`` objects' copies."""
    return Draws(tuple(p.repeat(times, 1) for p in draws.pool), draws.select.repeat(times, 1))


def averaging_draws(batch: int, draws_per_object: int, seed: int, n_points: int, pool_rate: int,
                    device: torch.device | str) -> Draws:
    """Draws for ``batch`` objects each repeated ``draws_per_object`` times in a row (object-major, as
    ``repeat_interleave`` lays them out), copy k of every object drawn from ``seed + k``."""
    return tiled(seeded_draws(range(seed, seed + draws_per_object), n_points, pool_rate, device), batch)
