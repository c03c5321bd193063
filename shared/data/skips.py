"""Why an object yields no training sample or no network input: one reason per skip, counted by callers."""

from __future__ import annotations

from enum import StrEnum


class SkipReason(StrEnum):
    """A clear, countable reason for skipping one object (values are stable counter keys)."""

    NO_BOX = "no_box"
    FEW_VISIBLE_PIXELS = "few_visible_pixels"
    BOX_OUTSIDE_IMAGE = "box_outside_image"
    FEW_VALID_POINTS = "few_valid_points"
    FEW_OBJECT_POINTS = "few_object_points"

    @property
    def message(self) -> str:
        """A sentence for logs and for the ``error`` field of an inference response."""
        return _MESSAGES[self]


_MESSAGES = {
    SkipReason.NO_BOX: "the object has no visible 2D box",
    SkipReason.FEW_VISIBLE_PIXELS: "the object has too few visible pixels",
    SkipReason.BOX_OUTSIDE_IMAGE: "the 2D box covers no pixel of the image",
    SkipReason.FEW_VALID_POINTS: "too few valid depth points in the box and 3D window",
    SkipReason.FEW_OBJECT_POINTS: "too few of the sampled points lie on the object",
}
