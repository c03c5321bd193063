"""Oriented 3D boxes of objects and axis-aligned 2D boxes in images (NumPy, float64).

CONVENTIONS
- An object's box is its tight bounding box in the canonical object frame, centred at the
  origin, with extents ``size_m = (sx, sy, sz)`` along the object's X, Y, Z axes, metres.
- Corner order (object frame), index = 4 * ix + 2 * iy + iz with ``i* = 0`` for the negative
  and 1 for the positive half-extent: corner 0 is (-x, -y, -z), corner 7 is (+x, +y, +z).
- 2D boxes ``bbox_xyxy = (x1, y1, x2, y2)`` are in pixel units; a box covering the pixels
  with columns u0..u1 and rows v0..v1 (inclusive) is ``(u0, v0, u1 + 1, v1 + 1)``, so
  ``x2 - x1`` is the width in pixels. Pixel centres follow geometry/camera.py.
"""

from __future__ import annotations

import numpy as np

_CORNER_SIGNS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)],
                         dtype=np.float64)


def box_corners_obj(size_m: np.ndarray) -> np.ndarray:
    """The 8 corners (8, 3) of a centred box with extents ``size_m`` (3,) in the object frame."""
    size = np.asarray(size_m, dtype=np.float64)
    if size.shape != (3,) or np.any(size < 0):
        raise ValueError(f"size_m must be 3 non-negative extents, got {size_m!r}")
    return _CORNER_SIGNS * (size / 2.0)


def box_corners_cam(rotation: np.ndarray, translation_m: np.ndarray, size_m: np.ndarray) -> np.ndarray:
    """Corners (8, 3) of the object box in the camera frame, for pose ``R_cam_from_obj``, ``t``; for a stack of
    rotations (..., 3, 3), one set per rotation (..., 8, 3)."""
    R = np.asarray(rotation, dtype=np.float64)
    t = np.asarray(translation_m, dtype=np.float64)
    return box_corners_obj(size_m) @ np.swapaxes(R, -1, -2) + t


def bbox_xyxy_from_mask(mask: np.ndarray) -> tuple[float, float, float, float] | None:
    """The tight 2D box of the True pixels of an (H, W) mask, or None for an empty mask."""
    rows = np.flatnonzero(np.any(mask, axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(np.any(mask, axis=0))
    return float(cols[0]), float(rows[0]), float(cols[-1] + 1), float(rows[-1] + 1)


def bbox_pixel_slices(bbox_xyxy: tuple[float, float, float, float], height: int, width: int
                      ) -> tuple[slice, slice] | None:
    """Row and column slices of the pixels whose centres lie inside a box, clipped to the image.

    Pixel (u, v) is inside when ``x1 - 0.5 <= u < x2 - 0.5`` and likewise for v, so that
    ``bbox_pixel_slices(bbox_xyxy_from_mask(m))`` selects exactly the mask's box. Returns
    None when the box covers no pixel of the image.
    """
    x1, y1, x2, y2 = bbox_xyxy
    u0 = max(int(np.ceil(x1 - 0.5)), 0)
    v0 = max(int(np.ceil(y1 - 0.5)), 0)
    u1 = min(int(np.ceil(x2 - 0.5)), width)
    v1 = min(int(np.ceil(y2 - 0.5)), height)
    if u1 <= u0 or v1 <= v0:
        return None
    return slice(v0, v1), slice(u0, u1)
