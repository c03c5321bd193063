"""Where a scene gets its objects: procedural instances of one split, or the user's meshes."""

from __future__ import annotations

import functools
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from fsnet.shared.categories import Category, check_category
from fsnet.shared.shapes.base import ObjectShape
from fsnet.shared.shapes.procedural import SPLITS, Split, instance_seed, make_procedural_shape
from fsnet.shared.shapes.user import Units, load_user_shapes


class ShapeSource:
    """Picks an object shape for a category with a caller's random generator.

    Procedural mode draws instance ``rng.integers(instances_per_category)`` of the split,
    i.e. seed ``instance_seed(split, index)``, so train and test scenes never share an
    instance; generated meshes are kept in an LRU cache of ``cache_size`` shapes. User
    mode (``user_dir`` given) picks uniformly among the category's loaded meshes, for both
    splits (a user's objects are the objects to learn, instance-level).

    Shapes are shared between calls: callers must not modify the returned meshes.
    """

    def __init__(self, categories: Sequence[str], split: Split = "train", user_dir: Path | None = None,
                 units: Units = "auto", instances_per_category: int = 1000, cache_size: int = 128) -> None:
        if split not in SPLITS:
            raise ValueError(f"unknown split {split!r}; expected 'train' or 'test'")
        if instances_per_category < 1:
            raise ValueError(f"instances_per_category must be >= 1, got {instances_per_category}")
        self.categories: tuple[Category, ...] = tuple(dict.fromkeys(check_category(c) for c in categories))
        if not self.categories:
            raise ValueError("a shape source needs at least one category")
        self.split = split
        self.instances_per_category = instances_per_category
        self.user_shapes = load_user_shapes(user_dir, units, self.categories) if user_dir is not None else None
        self._make = functools.lru_cache(maxsize=cache_size)(make_procedural_shape)

    def pick(self, category: str, rng: np.random.Generator) -> ObjectShape:
        """A shape of ``category`` (one of this source's categories), drawn with ``rng``."""
        name = check_category(category)
        if name not in self.categories:
            raise ValueError(f"category {name!r} is not among this source's categories "
                             f"({', '.join(self.categories)})")
        if self.user_shapes is not None:
            choices = self.user_shapes[name]
            return choices[int(rng.integers(len(choices)))]
        index = int(rng.integers(self.instances_per_category))
        return self._make(name, instance_seed(self.split, index))
