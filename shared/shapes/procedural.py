"""Procedural object shapes, one parametric family per category, deterministic from (category, seed).

CONVENTIONS
- :data:`SHAPE_FAMILIES` is the registry: a function decorated with :func:`register_shape_family`
  is the family of its category (docs/shapes.md, "Adding a category").
- Shapes come out in the canonical frame of their category (docs/conventions.md): metres,
  origin at the tight box centre, +Y up.
- The parameters of instance (category, seed) are drawn from
  ``np.random.default_rng([category index, seed])``, so the same pair gives byte-identical
  vertices and faces on the same machine, and no two categories share a stream.
- Instance seeds of the train and test splits never overlap: train instance i has seed
  2 i, test instance i has seed 2 i + 1 (:func:`instance_seed`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Literal

import numpy as np

from fsnet.shared.categories import Category, category_index, check_category
from fsnet.shared.shapes.base import ObjectShape
from fsnet.shared.shapes.bottle import bottle_parts, sample_bottle_params
from fsnet.shared.shapes.bowl import bowl_parts, sample_bowl_params
from fsnet.shared.shapes.camera import camera_parts, sample_camera_params
from fsnet.shared.shapes.can import can_parts, sample_can_params
from fsnet.shared.shapes.laptop import laptop_parts, sample_laptop_params
from fsnet.shared.shapes.mug import mug_parts, sample_mug_params
from fsnet.shared.shapes.parts import Part, assemble_shape

Split = Literal["train", "test"]
SPLITS: tuple[Split, ...] = ("train", "test")

#: A shape family: instance parameters drawn from the generator -> (parts, handle parts); handle
#: parts (empty but for a category with a handle) are marked in ``ObjectShape.handle_faces``.
ShapeFamily = Callable[[np.random.Generator], tuple[Sequence[Part], Sequence[Part]]]

#: The registry, category name -> shape family.
SHAPE_FAMILIES: dict[str, ShapeFamily] = {}


def register_shape_family(category: str) -> Callable[[ShapeFamily], ShapeFamily]:
    """Decorator: the function becomes the procedural family of ``category`` (a registered category)."""
    name = check_category(category)

    def register(family: ShapeFamily) -> ShapeFamily:
        if name in SHAPE_FAMILIES:
            raise ValueError(f"category {name!r} already has a shape family")
        SHAPE_FAMILIES[name] = family
        return family

    return register


def _without_handle(sample: Callable[[np.random.Generator], object],
                    build: Callable[..., list[Part]]) -> ShapeFamily:
    """The family of a category without a handle: parameters drawn by ``sample``, parts by ``build``."""
    return lambda rng: (build(sample(rng)), [])


register_shape_family("bottle")(_without_handle(sample_bottle_params, bottle_parts))
register_shape_family("bowl")(_without_handle(sample_bowl_params, bowl_parts))
register_shape_family("camera")(_without_handle(sample_camera_params, camera_parts))
register_shape_family("can")(_without_handle(sample_can_params, can_parts))
register_shape_family("laptop")(_without_handle(sample_laptop_params, laptop_parts))
register_shape_family("mug")(lambda rng: mug_parts(sample_mug_params(rng)))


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
        An ObjectShape with mesh_id ``procedural/<category>/<seed:06d>``; for a category with a
        handle (mugs), ``handle_faces`` marks the handle.
    """
    name: Category = check_category(category)
    if name not in SHAPE_FAMILIES:
        raise ValueError(f"category {name!r} has no procedural shape family (register_shape_family)")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"shape seed must be a non-negative integer, got {seed!r}")
    rng = np.random.default_rng([category_index(name), int(seed)])
    mesh_id = f"procedural/{name}/{int(seed):06d}"
    parts, handle_parts = SHAPE_FAMILIES[name](rng)
    return assemble_shape(name, mesh_id, parts, handle_parts=handle_parts)
