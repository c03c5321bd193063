"""The object categories (the six of NOCS) and what the rest of the code needs to know about them.

CONVENTIONS
- :data:`CATEGORY_SPECS` is the registry: a :class:`CategorySpec` given to :func:`register_category`
  is a category everywhere a category is looked up by name (validation, index, symmetry, mean size);
  its procedural shape family and its cage rule register against its name in their own modules
  (``fsnet.shared.shapes.procedural``, ``fsnet.shared.augment.cage_rules``). docs/shapes.md says how to add one.
- The canonical object frame of every category is defined in docs/conventions.md; the facts of a
  spec (symmetry, mean size) are stated in that frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

import numpy as np
from pydantic import AfterValidator, WithJsonSchema


@dataclass(frozen=True)
class CategorySpec:
    """What the code needs to know about one category, in its canonical frame.

    Attributes:
        name: the category's name in messages, configs and mesh ids.
        symmetric_about_y: poses are defined only up to a rotation about the canonical +Y axis.
        mean_size_m: mean tight-box size (x, y, z) in metres (the crop radius, user mesh scaling).
        handle: the object is symmetric about Y exactly in frames where its handle is hidden (a mug);
            its shape family marks the handle's faces and labels say whether the handle is visible.
    """

    name: str
    symmetric_about_y: bool
    mean_size_m: tuple[float, float, float]
    handle: bool = False

    def __post_init__(self) -> None:
        if len(self.mean_size_m) != 3 or not all(s > 0 for s in self.mean_size_m):
            raise ValueError(f"CategorySpec.mean_size_m must be 3 positive sizes, got {self.mean_size_m}")
        if self.handle and self.symmetric_about_y:
            raise ValueError(f"category {self.name!r}: a handle breaks the symmetry about Y")


#: The registry, name -> spec, in index order (the one-hot order of the network input).
CATEGORY_SPECS: dict[str, CategorySpec] = {}


def register_category(spec: CategorySpec) -> CategorySpec:
    """Make ``spec`` a known category, with the next index; the one step here a new category needs."""
    if spec.name in CATEGORY_SPECS:
        raise ValueError(f"category {spec.name!r} is already registered")
    CATEGORY_SPECS[spec.name] = spec
    return spec


# Mean sizes from the NOCS / FS-Net test code.
register_category(CategorySpec("bottle", symmetric_about_y=True, mean_size_m=(0.087, 0.220, 0.089)))
register_category(CategorySpec("bowl", symmetric_about_y=True, mean_size_m=(0.165, 0.080, 0.165)))
register_category(CategorySpec("camera", symmetric_about_y=False, mean_size_m=(0.088, 0.128, 0.156)))
register_category(CategorySpec("can", symmetric_about_y=True, mean_size_m=(0.068, 0.146, 0.072)))
register_category(CategorySpec("laptop", symmetric_about_y=False, mean_size_m=(0.346, 0.200, 0.335)))
register_category(CategorySpec("mug", symmetric_about_y=False, mean_size_m=(0.146, 0.083, 0.114), handle=True))

#: The categories registered above, in index order: the set message schemas publish (their enum)
#: and the shipped model's one-hot. One registered later (a test's toy) works wherever a category
#: is looked up by name, but is not in this tuple nor in the two tables below.
CATEGORIES: tuple[str, ...] = tuple(CATEGORY_SPECS)

#: Categories that are rotationally symmetric about their canonical +Y axis.
#: A mug counts as symmetric only in frames where its handle is not visible.
SYMMETRIC_ABOUT_Y: frozenset[str] = frozenset(c for c in CATEGORIES if CATEGORY_SPECS[c].symmetric_about_y)

#: Mean tight-box size (x, y, z) in metres per category.
MEAN_SIZE_M: dict[str, tuple[float, float, float]] = {c: CATEGORY_SPECS[c].mean_size_m for c in CATEGORIES}


class UnknownCategoryError(ValueError):
    """Raised for a category name that is not registered."""


def check_category(name: str) -> str:
    """Return ``name`` if it is a registered category, else raise a clear error naming it."""
    if name not in CATEGORY_SPECS:
        raise UnknownCategoryError(f"unknown category {name!r}; expected one of {', '.join(CATEGORY_SPECS)}")
    return name


def category_spec(name: str) -> CategorySpec:
    """The registered spec of a category."""
    return CATEGORY_SPECS[check_category(name)]


#: A category name in pydantic schemas: any registered category validates; the published JSON
#: schema is the enum of :data:`CATEGORIES`, as the former ``Literal`` of the six gave.
Category = Annotated[str, AfterValidator(check_category),
                     WithJsonSchema({"enum": list(CATEGORIES), "type": "string"})]


def parse_categories(text: str | None) -> tuple[Category, ...]:
    """Parse a comma-separated category list (``"bottle,mug"``); ``None`` or ``""`` means all six."""
    if not text:
        return CATEGORIES
    names = [part.strip() for part in text.split(",") if part.strip()]
    return tuple(dict.fromkeys(check_category(n) for n in names))


def category_index(name: str) -> int:
    """Index of a category in registration order (:data:`CATEGORIES` first)."""
    return list(CATEGORY_SPECS).index(check_category(name))


def is_symmetric(category: str, handle_visible: bool = True) -> bool:
    """Whether poses of this object are defined only up to a rotation about its Y axis."""
    spec = category_spec(category)
    return spec.symmetric_about_y or (spec.handle and not handle_visible)


def mean_size_m(category: str) -> np.ndarray:
    """Mean tight-box size of a category, shape (3,), float64, metres."""
    return np.asarray(category_spec(category).mean_size_m, dtype=np.float64)
