"""Procedural object shapes, one parametric family per category, deterministic from (category, seed).

CONVENTIONS
- Shapes come out in the canonical frame of their category (docs/conventions.md): metres,
  origin at the tight box centre, +Y up.
- The parameters of instance (category, seed) are drawn from
  ``np.random.default_rng([category index, seed])``, so the same pair gives byte-identical
  vertices and faces on the same machine, and no two categories share a stream.
- Instance seeds of the train and test splits never overlap: train instance i has seed
  2 i, test instance i has seed 2 i + 1 (:func:`instance_seed`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal

import numpy as np

from shared.categories import Category, category_index, check_category
from shared.shapes.base import ObjectShape
from shared.shapes.bottle import bottle_parts, sample_bottle_params
from shared.shapes.bowl import bowl_parts, sample_bowl_params
from shared.shapes.camera import camera_parts, sample_camera_params
from shared.shapes.can import can_parts, sample_can_params
from shared.shapes.laptop import laptop_parts, sample_laptop_params
from shared.shapes.mug import mug_parts, sample_mug_params
from shared.shapes.parts import Part, assemble_shape

Split = Literal["train", "test"]
SPLITS: tuple[Split, ...] = ("train", "test")

_BUILDERS: dict[str, Callable[[np.random.Generator], list[Part]]] = {
    "bottle": lambda rng: bottle_parts(sample_bottle_params(rng)),
    "bowl": lambda rng: bowl_parts(sample_bowl_params(rng)),
    "camera": lambda rng: camera_parts(sample_camera_params(rng)),
    "can": lambda rng: can_parts(sample_can_params(rng)),
    "laptop": lambda rng: laptop_parts(sample_laptop_params(rng)),
}


def instance_seed(split: Split, index: int) -> int:
    """The shape seed of instance ``index`` (>= 0) of a split: 2 index for train, 2 index + 1 for test."""
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; expected 'train' or 'test'")
    if isinstance(index, bool) or not isinstance(index, int | np.integer) or index < 0:
        raise ValueError(f"instance index must be a non-negative integer, got {index!r}")
    return 2 * int(index) + (0 if split == "train" else 1)


def seed_split(seed: int) -> Split:
    """The split a shape seed belongs to (the inverse of :func:`instance_seed`)."""
    return "train" if seed % 2 == 0 else "test"


def make_procedural_shape(category: str, seed: int) -> ObjectShape:
    """Generate instance ``seed`` (>= 0) of a category's procedural family.

    Returns:
        An ObjectShape with mesh_id ``procedural/<category>/<seed:06d>``; for mugs,
        ``handle_faces`` marks the handle.
    """
    name: Category = check_category(category)
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"shape seed must be a non-negative integer, got {seed!r}")
    rng = np.random.default_rng([category_index(name), int(seed)])
    mesh_id = f"procedural/{name}/{int(seed):06d}"
    if name == "mug":
        body, handle = mug_parts(sample_mug_params(rng))
        return assemble_shape(name, mesh_id, body, handle_parts=handle)
    return assemble_shape(name, mesh_id, _BUILDERS[name](rng))
