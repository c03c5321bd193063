"""The six NOCS object categories and what the rest of the code needs to know about them.

The canonical object frame of every category is defined in docs/conventions.md; the
facts below (symmetry, mean size) are stated in that frame.
"""

from __future__ import annotations

from typing import Literal, get_args

import numpy as np

Category = Literal["bottle", "bowl", "camera", "can", "laptop", "mug"]

#: Category names in their fixed index order (the one-hot order of the network input).
CATEGORIES: tuple[Category, ...] = get_args(Category)

#: Categories that are rotationally symmetric about their canonical +Y axis.
#: A mug counts as symmetric only in frames where its handle is not visible.
SYMMETRIC_ABOUT_Y: frozenset[str] = frozenset({"bottle", "bowl", "can"})

#: Mean tight-box size (x, y, z) in metres per category, from the NOCS / FS-Net test code.
MEAN_SIZE_M: dict[str, tuple[float, float, float]] = {
    "bottle": (0.087, 0.220, 0.089),
    "bowl": (0.165, 0.080, 0.165),
    "camera": (0.088, 0.128, 0.156),
    "can": (0.068, 0.146, 0.072),
    "laptop": (0.346, 0.200, 0.335),
    "mug": (0.146, 0.083, 0.114),
}


class UnknownCategoryError(ValueError):
    """Raised for a category name that is not one of :data:`CATEGORIES`."""


def check_category(name: str) -> Category:
    """Return ``name`` if it is a known category, else raise a clear error naming it."""
    if name not in CATEGORIES:
        raise UnknownCategoryError(f"unknown category {name!r}; expected one of {', '.join(CATEGORIES)}")
    return name  # type: ignore[return-value]


def parse_categories(text: str | None) -> tuple[Category, ...]:
    """Parse a comma-separated category list (``"bottle,mug"``); ``None`` or ``""`` means all six."""
    if not text:
        return CATEGORIES
    names = [part.strip() for part in text.split(",") if part.strip()]
    return tuple(dict.fromkeys(check_category(n) for n in names))


def category_index(name: str) -> int:
    """Index of a category in :data:`CATEGORIES`."""
    return CATEGORIES.index(check_category(name))


def is_symmetric(category: str, handle_visible: bool = True) -> bool:
    """Whether poses of this object are defined only up to a rotation about its Y axis."""
    check_category(category)
    if category == "mug":
        return not handle_visible
    return category in SYMMETRIC_ABOUT_Y


def mean_size_m(category: str) -> np.ndarray:
    """Mean tight-box size of a category, shape (3,), float64, metres."""
    return np.asarray(MEAN_SIZE_M[check_category(category)], dtype=np.float64)
