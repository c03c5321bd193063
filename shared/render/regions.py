"""Pixel regions that certainly contain an object's projection, from its 3D box alone.

CONVENTIONS
- Pixel centres at integers (docs/conventions.md): pixel (u, v) covers [u - 0.5, u + 0.5).
- A :class:`PixelRegion` is the half-open integer range ``[u0, u1) x [v0, v1)`` of pixel
  columns and rows. It may extend beyond the image (for objects cut by the image border).

An object lies inside its box, and the perspective image of a box in front of the camera
is the convex hull of its projected corners, so the pixels whose centres fall inside the
bounding rectangle of those corners (plus a one-pixel margin against rounding) contain
every pixel the object can cover.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fsnet.shared.geometry.boxes import box_corners_cam
from fsnet.shared.geometry.camera import project_points

#: Corners nearer than this (metres) make the projection unbounded; the region is then the canvas.
_MIN_CORNER_Z_M = 1e-3


@dataclass(frozen=True)
class PixelRegion:
    """Pixel columns ``u0 <= u < u1`` and rows ``v0 <= v < v1`` (ints; may lie outside the image)."""

    u0: int
    v0: int
    u1: int
    v1: int

    @property
    def width(self) -> int:
        return self.u1 - self.u0

    @property
    def height(self) -> int:
        return self.v1 - self.v0

    def is_empty(self) -> bool:
        return self.u1 <= self.u0 or self.v1 <= self.v0

    def intersect(self, other: PixelRegion) -> PixelRegion:
        return PixelRegion(max(self.u0, other.u0), max(self.v0, other.v0),
                           min(self.u1, other.u1), min(self.v1, other.v1))

    def slices(self) -> tuple[slice, slice]:
        """(rows, columns) slices; only meaningful for a region inside the image."""
        return slice(self.v0, self.v1), slice(self.u0, self.u1)


def image_region(height: int, width: int) -> PixelRegion:
    return PixelRegion(0, 0, width, height)


def canvas_region(height: int, width: int) -> PixelRegion:
    """The image grown by one image size on every side (BOP counts silhouettes on such a 3x canvas)."""
    return PixelRegion(-width, -height, 2 * width, 2 * height)


def object_region(T_cam_from_obj: np.ndarray, size_m: np.ndarray, K: np.ndarray, height: int,
                  width: int) -> PixelRegion:
    """The pixels an object with box extents ``size_m`` (3,) can cover, clipped to the 3x canvas.

    Args:
        T_cam_from_obj: (4, 4) object pose.
        size_m: (3,) tight box extents of the object, metres.
        K: (3, 3) intrinsics.
        height, width: image size in pixels.
    Returns:
        A region inside :func:`canvas_region` (empty when the box is entirely behind the camera).
    """
    corners = box_corners_cam(T_cam_from_obj[:3, :3], T_cam_from_obj[:3, 3], size_m)
    canvas = canvas_region(height, width)
    if np.all(corners[:, 2] <= 0.0):
        return PixelRegion(0, 0, 0, 0)
    if np.any(corners[:, 2] < _MIN_CORNER_Z_M):
        return canvas
    uv = project_points(corners, K)
    lo = np.floor(uv.min(axis=0)) - 1
    hi = np.ceil(uv.max(axis=0)) + 2
    lo = np.maximum(lo, (canvas.u0, canvas.v0))
    hi = np.minimum(hi, (canvas.u1, canvas.v1))
    return PixelRegion(int(lo[0]), int(lo[1]), int(hi[0]), int(hi[1]))


__all__ = ["PixelRegion", "canvas_region", "image_region", "object_region"]
