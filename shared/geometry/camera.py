"""Pinhole camera: projection and back-projection (NumPy, float64).

CONVENTIONS
- Camera frame: OpenCV. x right, y down, z forward (out of the lens). Metres.
- Pixel coordinates (u, v): u is the column (grows with x), v the row (grows with y).
  The centre of the pixel in column i and row j is at exactly (u, v) = (i, j); its area
  spans [i - 0.5, i + 0.5) x [j - 0.5, j + 0.5). This is OpenCV's convention; OpenGL-style
  renderers that sample pixel i at i + 0.5 must shift the principal point by half a pixel.
- Intrinsics ``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` in pixels; no skew, no distortion.
- Depth images hold z-depth (the z coordinate of the surface point in the camera frame),
  not the distance along the ray. 0 means "no measurement".
- Projection: ``u = fx * x / z + cx``, ``v = fy * y / z + cy``. Back-projection is its exact
  inverse: ``x = (u - cx) * z / fx``, ``y = (v - cy) * z / fy``.
"""

from __future__ import annotations

import numpy as np


def intrinsics_matrix(fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """The 3x3 pinhole matrix ``K`` (float64)."""
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], dtype=np.float64)


def _unpack_K(K: np.ndarray) -> tuple[float, float, float, float]:
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3):
        raise ValueError(f"K must be 3x3, got shape {K.shape}")
    return K[0, 0], K[1, 1], K[0, 2], K[1, 2]


def project_points(points_cam_m: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Pixel coordinates (N, 2) of camera-frame points (N, 3). Points need z > 0."""
    p = np.asarray(points_cam_m, dtype=np.float64)
    fx, fy, cx, cy = _unpack_K(K)
    z = p[..., 2]
    return np.stack([fx * p[..., 0] / z + cx, fy * p[..., 1] / z + cy], axis=-1)


def backproject_pixels(uv_px: np.ndarray, depth_m: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Camera-frame points (N, 3) of pixels (N, 2) at z-depths (N,)."""
    uv = np.asarray(uv_px, dtype=np.float64)
    z = np.asarray(depth_m, dtype=np.float64)
    fx, fy, cx, cy = _unpack_K(K)
    return np.stack([(uv[..., 0] - cx) * z / fx, (uv[..., 1] - cy) * z / fy, z], axis=-1)


def depth_to_points(depth_m: np.ndarray, K: np.ndarray, mask: np.ndarray | None = None
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Back-project every valid pixel of a z-depth image.

    Args:
        depth_m: (H, W) z-depth in metres; 0 or non-finite means no measurement.
        K: (3, 3) intrinsics.
        mask: optional (H, W) bool; only pixels inside it are returned.
    Returns:
        points_cam_m: (N, 3) float64 camera-frame points, in row-major pixel order.
        pixels_vu: (N, 2) int64 (row, column) index of each point.
    """
    depth = np.asarray(depth_m)
    valid = np.isfinite(depth) & (depth > 0)
    if mask is not None:
        valid &= np.asarray(mask, dtype=bool)
    v, u = np.nonzero(valid)
    uv = np.stack([u, v], axis=-1)
    return backproject_pixels(uv, depth[v, u], K), np.stack([v, u], axis=-1)


def pixel_grid(height: int, width: int) -> np.ndarray:
    """(H, W, 2) float64 array of the (u, v) centre of every pixel."""
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    return np.stack([u, v], axis=-1)
