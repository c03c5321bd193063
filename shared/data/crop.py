"""Per-object preprocessing: a 2D box on a depth image -> windowed, back-projected, sampled points.

The trainer (on a jittered ground-truth box) and the inference service (on a detection box) both
call :func:`crop_object`, so that training and test inputs are made by the same code; only the box
source differs. Nothing here looks at ground truth.

CONVENTIONS
- ``depth_m`` (H, W) is z-depth in metres; 0 or non-finite means no measurement. ``K`` is the
  3x3 pinhole matrix in pixels. Both as in geometry/camera.py.
- ``bbox_xyxy = (x1, y1, x2, y2)`` in pixels; the pixels inside it are those of
  ``geometry.bbox_pixel_slices`` (centre (u, v) with ``x1 - 0.5 <= u < x2 - 0.5``, same for v).
- Points are in the camera frame (OpenCV), metres, NOT centred. ``pixels_vu`` are (row, column)
  indices into the full image.
- 3D window: a sphere of radius ``r`` around a centre estimate ``c`` made from the crop itself,
  ``c`` = coordinate-wise median of the valid points whose pixels lie in the central
  ``centre_fraction`` of the box (of all its valid points when that part has none), and
  ``r = radius_scale * |mean_size_m(category)|`` (the category's mean box diagonal).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fsnet.shared.categories import mean_size_m
from fsnet.shared.config import Config, bounded
from fsnet.shared.data.skips import SkipReason
from fsnet.shared.geometry import backproject_pixels, bbox_pixel_slices


@dataclass(frozen=True)
class CropConfig(Config):
    """How a box becomes network input points; the same values at training and inference.

    Attributes:
        n_points: points per object handed to the network (the preset's point count).
        min_points: fewest valid points in box and window for a usable crop; fewer gives
            ``SkipReason.FEW_VALID_POINTS``.
        radius_scale: window radius in units of the category's mean box diagonal. 1.0 keeps the
            whole object while the centre estimate lies on its surface and the object is at most
            about 1.4x the mean size, and cuts the far background.
        centre_fraction: side of the central part of the box, as a fraction of the box side, whose
            points make the centre estimate (the box centre is on the object far more often than
            its rim).
    """

    n_points: int = bounded(1028, ge=1)
    min_points: int = bounded(32, ge=1)
    radius_scale: float = bounded(1.0, gt=0)
    centre_fraction: float = bounded(0.5, gt=0, le=1)


@dataclass(frozen=True, eq=False)
class WindowedPoints:
    """Every valid point of a box that lies in its 3D window, before sampling.

    Attributes:
        points_cam_m: (M, 3) float64 camera-frame points, in row-major pixel order.
        pixels_vu: (M, 2) int64 (row, column) of each point in the full image.
        centre_cam_m: (3,) float64 window centre estimate, camera frame, metres.
        window_radius_m: radius of the spherical window, metres.
    """

    points_cam_m: np.ndarray
    pixels_vu: np.ndarray
    centre_cam_m: np.ndarray
    window_radius_m: float


@dataclass(frozen=True, eq=False)
class ObjectPoints:
    """The network input of one object: exactly ``n_points`` sampled points of the window.

    Attributes:
        points_cam_m: (n_points, 3) float32 camera-frame points, metres, not centred.
        pixels_vu: (n_points, 2) int64 (row, column) of each point in the full image.
        n_valid: number of distinct valid points in box and window that were sampled from;
            when it is below ``n_points`` every one of them appears at least once.
        centre_cam_m: (3,) float64 window centre estimate, camera frame, metres.
        window_radius_m: radius of the spherical window, metres.
    """

    points_cam_m: np.ndarray
    pixels_vu: np.ndarray
    n_valid: int
    centre_cam_m: np.ndarray
    window_radius_m: float


def window_radius_m(category: str, radius_scale: float) -> float:
    """Radius of the 3D window for a category: ``radius_scale * |mean_size_m(category)|``, metres."""
    return float(radius_scale * np.linalg.norm(mean_size_m(category)))


def crop_object(depth_m: np.ndarray, K: np.ndarray, bbox_xyxy: tuple[float, float, float, float],
                category: str, config: CropConfig, rng: np.random.Generator) -> ObjectPoints | SkipReason:
    """The network input points of one object box: the one path for training and inference.

    Args:
        depth_m: (H, W) z-depth, metres; 0 or non-finite = no measurement.
        K: (3, 3) intrinsics, pixels.
        bbox_xyxy: the object's 2D box, pixels (a jittered ground-truth box or a detection).
        category: the object's category (sets the window radius).
        config: crop parameters.
        rng: source of the sampling randomness; the result is a function of its state.
    Returns:
        :class:`ObjectPoints`, or the :class:`SkipReason` why the box gives no usable crop.
    """
    return object_points(depth_m, K, bbox_xyxy, config.n_points, rng,
                         window_radius_m=window_radius_m(category, config.radius_scale),
                         min_points=config.min_points, centre_fraction=config.centre_fraction)


def object_points(depth_m: np.ndarray, K: np.ndarray, bbox_xyxy: tuple[float, float, float, float],
                  n_points: int, rng: np.random.Generator, *, window_radius_m: float, min_points: int = 32,
                  centre_fraction: float = 0.5) -> ObjectPoints | SkipReason:
    """Back-project the box, keep its 3D window, and sample exactly ``n_points`` points.

    Sampling is without replacement when the window holds at least ``n_points`` points; otherwise
    every point is kept once and the remainder is drawn with replacement, then all are shuffled.

    Args:
        depth_m: (H, W) z-depth, metres.
        K: (3, 3) intrinsics, pixels.
        bbox_xyxy: 2D box, pixels.
        n_points: number of points to return (>= 1).
        rng: sampling randomness.
        window_radius_m: radius of the spherical window around the centre estimate, metres.
        min_points: fewest valid windowed points for a usable crop (>= 1).
        centre_fraction: see :class:`CropConfig`.
    Returns:
        :class:`ObjectPoints`, or ``SkipReason.BOX_OUTSIDE_IMAGE`` / ``SkipReason.FEW_VALID_POINTS``.
    """
    if n_points < 1:
        raise ValueError(f"n_points must be >= 1, got {n_points}")
    if min_points < 1:
        raise ValueError(f"min_points must be >= 1, got {min_points}")
    window = _window_pixels(depth_m, K, bbox_xyxy, window_radius_m, centre_fraction)
    if isinstance(window, SkipReason):
        return window
    n_valid = len(window.pixels_vu)
    if n_valid < min_points:
        return SkipReason.FEW_VALID_POINTS
    # Sample pixels first: back-projecting only the chosen ones gives the same points, for less work.
    pixels = window.pixels_vu[_sample_indices(n_valid, n_points, rng)]
    return ObjectPoints(points_cam_m=_backproject(depth_m, K, pixels).astype(np.float32), pixels_vu=pixels,
                        n_valid=n_valid, centre_cam_m=window.centre_cam_m,
                        window_radius_m=window.window_radius_m)


def windowed_points(depth_m: np.ndarray, K: np.ndarray, bbox_xyxy: tuple[float, float, float, float], *,
                    window_radius_m: float, centre_fraction: float = 0.5) -> WindowedPoints | SkipReason:
    """All valid points of a box inside its 3D window (deterministic; no sampling).

    Returns:
        :class:`WindowedPoints` (possibly empty of points after the window), or
        ``SkipReason.BOX_OUTSIDE_IMAGE`` when the box covers no pixel, or
        ``SkipReason.FEW_VALID_POINTS`` when no pixel of the box has a depth.
    """
    window = _window_pixels(depth_m, K, bbox_xyxy, window_radius_m, centre_fraction)
    if isinstance(window, SkipReason):
        return window
    return WindowedPoints(points_cam_m=_backproject(depth_m, K, window.pixels_vu), pixels_vu=window.pixels_vu,
                          centre_cam_m=window.centre_cam_m, window_radius_m=window.window_radius_m)


@dataclass(frozen=True, eq=False)
class _WindowPixels:
    pixels_vu: np.ndarray  # (M, 2) int64, row-major
    centre_cam_m: np.ndarray
    window_radius_m: float


def _window_pixels(depth_m: np.ndarray, K: np.ndarray, bbox_xyxy: tuple[float, float, float, float],
                   window_radius_m: float, centre_fraction: float) -> _WindowPixels | SkipReason:
    """The (row, column) pixels of the box whose valid points lie in the 3D window."""
    depth = _checked_depth(depth_m)
    box = _checked_bbox(bbox_xyxy)
    if not window_radius_m > 0:
        raise ValueError(f"window_radius_m must be > 0, got {window_radius_m}")
    if not 0 < centre_fraction <= 1:
        raise ValueError(f"centre_fraction must be in (0, 1], got {centre_fraction}")
    slices = bbox_pixel_slices(box, *depth.shape)
    if slices is None:
        return SkipReason.BOX_OUTSIDE_IMAGE
    rows, cols = slices
    crop = depth[rows, cols]
    valid = np.isfinite(crop) & (crop > 0)
    if not valid.any():
        return SkipReason.FEW_VALID_POINTS
    K = np.asarray(K, dtype=np.float64)
    centre = _centre_estimate(depth, K, box, centre_fraction, fallback=(rows, cols))
    # Window test on the pixel grid, p = z * ((u - cx) / fx, (v - cy) / fy, 1): no (M, 3) array of
    # every box point is built (a large box holds 10^5 valid pixels).
    ray_x = (np.arange(cols.start, cols.stop) - K[0, 2]) / K[0, 0]
    ray_y = (np.arange(rows.start, rows.stop) - K[1, 2]) / K[1, 1]
    with np.errstate(invalid="ignore"):
        distance2 = ((crop * ray_x[None, :] - centre[0]) ** 2 + (crop * ray_y[:, None] - centre[1]) ** 2
                     + (crop - centre[2]) ** 2)
        inside = valid & (distance2 <= window_radius_m ** 2)
    return _WindowPixels(pixels_vu=_pixels_where(inside, rows, cols), centre_cam_m=centre,
                         window_radius_m=float(window_radius_m))


def _centre_estimate(depth: np.ndarray, K: np.ndarray, box: tuple[float, float, float, float],
                     centre_fraction: float, fallback: tuple[slice, slice]) -> np.ndarray:
    """Coordinate-wise median of the valid points in the central part of the box.

    The central part is the box scaled by ``centre_fraction`` about its centre, with the same
    pixel-membership rule; when it holds no valid pixel, all valid pixels of the box (``fallback``).
    """
    x1, y1, x2, y2 = box
    half_w, half_h = 0.5 * centre_fraction * (x2 - x1), 0.5 * centre_fraction * (y2 - y1)
    cu, cv = 0.5 * (x1 + x2), 0.5 * (y1 + y2)
    central = bbox_pixel_slices((cu - half_w, cv - half_h, cu + half_w, cv + half_h), *depth.shape)
    points = _valid_points(depth, K, *central) if central is not None else np.empty((0, 3))
    if len(points) == 0:
        points = _valid_points(depth, K, *fallback)
    return np.median(points, axis=0)


def _valid_points(depth: np.ndarray, K: np.ndarray, rows: slice, cols: slice) -> np.ndarray:
    crop = depth[rows, cols]
    return _backproject(depth, K, _pixels_where(np.isfinite(crop) & (crop > 0), rows, cols))


def _pixels_where(keep: np.ndarray, rows: slice, cols: slice) -> np.ndarray:
    """(M, 2) int64 (row, column) image pixels of the True entries of a crop mask, row-major."""
    v, u = np.nonzero(keep)
    return np.stack([v + rows.start, u + cols.start], axis=-1).astype(np.int64)


def _backproject(depth: np.ndarray, K: np.ndarray, pixels_vu: np.ndarray) -> np.ndarray:
    """(M, 3) float64 camera-frame points of (row, column) pixels at their depths."""
    v, u = pixels_vu[:, 0], pixels_vu[:, 1]
    return backproject_pixels(np.stack([u, v], axis=-1), np.asarray(depth)[v, u], K)


def _sample_indices(n_valid: int, n_points: int, rng: np.random.Generator) -> np.ndarray:
    if n_valid >= n_points:
        return rng.choice(n_valid, size=n_points, replace=False)
    extra = rng.integers(0, n_valid, size=n_points - n_valid)
    return rng.permutation(np.concatenate([np.arange(n_valid), extra]))


def _checked_depth(depth_m: np.ndarray) -> np.ndarray:
    depth = np.asarray(depth_m)
    if depth.ndim != 2 or not np.issubdtype(depth.dtype, np.floating):
        raise ValueError(f"depth_m must be an (H, W) float array in metres, got {depth.dtype} {depth.shape}")
    return depth


def _checked_bbox(bbox_xyxy: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    box = np.asarray(bbox_xyxy, dtype=np.float64)
    if box.shape != (4,) or not np.all(np.isfinite(box)) or box[2] <= box[0] or box[3] <= box[1]:
        raise ValueError(f"bbox_xyxy must be 4 finite values (x1, y1, x2, y2) with x2 > x1 and y2 > y1, "
                         f"got {bbox_xyxy!r}")
    return float(box[0]), float(box[1]), float(box[2]), float(box[3])
