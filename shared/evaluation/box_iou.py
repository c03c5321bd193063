"""Exact intersection volume and IoU of two oriented 3D boxes (NumPy + qhull, float64).

CONVENTIONS
- A box is given by its pose ``R_cam_from_obj`` (3, 3), ``t`` (3,) in metres and its extents
  ``size_m = (sx, sy, sz)`` (3,) along the object's X, Y, Z axes: the set
  ``{R @ p + t : |p_i| <= size_i / 2}`` (shared/geometry/boxes.py, docs/conventions.md).
- Volumes are in cubic metres (``*_m3``); the IoU is dimensionless, in [0, 1].

Method (exact up to floating-point rounding; no sampling, no axis-aligned approximation): the
intersection of two boxes is a convex polytope, and each of its vertices is one of
  1. a corner of one box that lies inside the other,
  2. a point where an edge of one box crosses a face of the other.
All candidates are computed at once, and the volume is that of their convex hull (qhull).
Fewer than 4 candidates, or candidates that span no volume (boxes that only touch at a face, an
edge or a corner), give 0. A box with a zero extent has zero volume; the IoU of two zero-volume
boxes is defined as 0.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from fsnet.shared.geometry.boxes import box_corners_obj

_SIGNS = box_corners_obj(np.array([2.0, 2.0, 2.0]))  # (8, 3) corner signs, conventions order
#: The 12 edges of a box as pairs of corner indices: corners that differ in exactly one sign.
BOX_EDGES = np.array([(i, j) for i in range(8) for j in range(i + 1, 8)
                      if np.count_nonzero(_SIGNS[i] != _SIGNS[j]) == 1])


def _inside(points: np.ndarray, half_m: np.ndarray, tol_m: float) -> np.ndarray:
    """(N,) bool: which points (N, 3) lie in the centred axis-aligned box ``|x_i| <= half_i`` (within tol)."""
    return np.all(np.abs(points) <= half_m + tol_m, axis=1)


def _edge_face_crossings(corners: np.ndarray, half_m: np.ndarray, tol_m: float) -> np.ndarray:
    """Points (M, 3) where the 12 edges of a box (corners (8, 3)) cross the faces of ``|x_i| <= half_i``."""
    p, q = corners[BOX_EDGES[:, 0]], corners[BOX_EDGES[:, 1]]  # (12, 3) edge ends
    d = q - p
    out = []
    for axis in range(3):
        for plane in (-half_m[axis], half_m[axis]):
            with np.errstate(divide="ignore", invalid="ignore"):
                s = (plane - p[:, axis]) / d[:, axis]
            hit = np.isfinite(s) & (s >= 0.0) & (s <= 1.0)
            x = p[hit] + s[hit, None] * d[hit]
            x[:, axis] = plane  # exactly on the face, whatever the rounding of s
            out.append(x[_inside(x, half_m, tol_m)])
    return np.concatenate(out)


def _intersection_vertices(half_a: np.ndarray, corners_b: np.ndarray, half_b: np.ndarray,
                           rot_b_in_a: np.ndarray, centre_b_in_a: np.ndarray, tol_m: float) -> np.ndarray:
    """Candidate vertices (K, 3) of ``a & b``, in a's frame; b given by its corners in a's frame."""
    corners_a = _SIGNS * half_a
    corners_a_in_b = (corners_a - centre_b_in_a) @ rot_b_in_a  # rows: R^T (x - c)
    crossings_a_in_b = _edge_face_crossings(corners_a_in_b, half_b, tol_m)
    return np.concatenate([
        corners_b[_inside(corners_b, half_a, tol_m)],
        corners_a[_inside(corners_a_in_b, half_b, tol_m)],
        _edge_face_crossings(corners_b, half_a, tol_m),
        crossings_a_in_b @ rot_b_in_a.T + centre_b_in_a,
    ])


def box_intersection_volume_m3(rotation_a: np.ndarray, translation_a_m: np.ndarray, size_a_m: np.ndarray,
                               rotation_b: np.ndarray, translation_b_m: np.ndarray, size_b_m: np.ndarray) -> float:
    """Exact volume (m^3) of the intersection of two oriented boxes.

    Args:
        rotation_a, rotation_b: (3, 3) ``R_cam_from_obj`` of each box (proper rotations).
        translation_a_m, translation_b_m: (3,) box centres in the camera frame, metres.
        size_a_m, size_b_m: (3,) non-negative extents along each box's own X, Y, Z, metres.
    Returns:
        The intersection volume in m^3, >= 0.
    """
    Ra, Rb = np.asarray(rotation_a, np.float64), np.asarray(rotation_b, np.float64)
    half_a = np.asarray(size_a_m, np.float64) / 2.0
    half_b = np.asarray(size_b_m, np.float64) / 2.0
    if np.any(half_a <= 0) or np.any(half_b <= 0):
        return 0.0
    # Work in box a's frame, where a is the centred axis-aligned box |x_i| <= half_a_i: its faces are
    # then exact, and coordinates stay of the order of the boxes' size.
    rot_b_in_a = Ra.T @ Rb
    centre_b_in_a = Ra.T @ (np.asarray(translation_b_m, np.float64) - np.asarray(translation_a_m, np.float64))
    if np.linalg.norm(centre_b_in_a) > np.linalg.norm(half_a) + np.linalg.norm(half_b):
        return 0.0  # the bounding spheres are disjoint
    corners_b = (_SIGNS * half_b) @ rot_b_in_a.T + centre_b_in_a
    scale = float(max(half_a.max(), half_b.max()))
    tol_m = 1e-12 * scale
    vertices = _intersection_vertices(half_a, corners_b, half_b, rot_b_in_a, centre_b_in_a, tol_m)
    if len(vertices) < 4:
        return 0.0
    centred = vertices - vertices.mean(axis=0)
    # A flat or degenerate candidate set (touching boxes) spans no volume; qhull would refuse it.
    if np.linalg.svd(centred, compute_uv=False)[-1] <= 1e-9 * scale:
        return 0.0
    try:
        return float(ConvexHull(centred).volume)
    except QhullError:
        return 0.0  # thinner than qhull can resolve: a volume of the order of tol, i.e. zero


def box_iou_3d(rotation_a: np.ndarray, translation_a_m: np.ndarray, size_a_m: np.ndarray,
               rotation_b: np.ndarray, translation_b_m: np.ndarray, size_b_m: np.ndarray) -> float:
    """Exact 3D IoU of two oriented boxes: ``V(a & b) / (V(a) + V(b) - V(a & b))``, in [0, 1].

    Arguments as in :func:`box_intersection_volume_m3`. Returns 0 when both boxes have zero volume.
    """
    inter = box_intersection_volume_m3(rotation_a, translation_a_m, size_a_m, rotation_b, translation_b_m, size_b_m)
    union = float(np.prod(size_a_m)) + float(np.prod(size_b_m)) - inter
    if union <= 0.0:
        return 0.0
    return float(np.clip(inter / union, 0.0, 1.0))
