"""Objects placed against each other: convex footprint polygons on the table and their distance.

CONVENTIONS
- World frame of shared/render/scene.py: +Z up, table top at z = 0, metres.
- A hull footprint is the 2D convex hull of an object's mesh vertices, rotated into the world and
  projected on the table (their x, y): (K, 2), counter-clockwise, no repeated vertex. It is given
  relative to the object's origin (add the origin's x, y to put it on the table) unless said otherwise.
- The mesh lies inside the convex hull of its vertices, so two objects whose hull footprints do not
  intersect cannot interpenetrate, whatever their heights.
- Polygons are closed sets: two that share a boundary point intersect (distance 0).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from fsnet.shared.render.placement import disc_is_clear

#: Gap left between the hull footprints of two touching objects: at least this...
CONTACT_GAP_M = 0.5e-3
#: ...and at most this much more (the bisection's final bracket).
CONTACT_TOLERANCE_M = 0.5e-3


def hull_footprint_m(vertices_obj_m: np.ndarray, R_world_from_obj: np.ndarray) -> np.ndarray:
    """(K, 2) hull footprint of the vertices (N, 3, object frame) under ``R_world_from_obj``."""
    xy = (np.asarray(vertices_obj_m, dtype=np.float64) @ np.asarray(R_world_from_obj).T)[:, :2]
    try:
        hull = ConvexHull(xy)
    except QhullError:  # a flat mesh standing on edge: its shadow is a segment, joggled into a sliver
        hull = ConvexHull(xy, qhull_options="QJ")
    return xy[hull.vertices]  # qhull lists 2D hull vertices counter-clockwise


def _edges(polygon: np.ndarray) -> np.ndarray:
    """(K, 2) edge vectors: vertex k to vertex k + 1 (and the last back to the first)."""
    return np.concatenate([polygon[1:], polygon[:1]]) - polygon


def polygons_intersect(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two convex polygons (K, 2) share a point (separating-axis theorem).

    Two convex polygons are disjoint exactly when some edge normal of one of them separates their
    projections.
    """
    normals = np.concatenate([_edges(a), _edges(b)]) @ np.array([[0.0, -1.0], [1.0, 0.0]])  # edges turned -90°
    pa, pb = a @ normals.T, b @ normals.T
    separated = (pa.max(axis=0) < pb.min(axis=0)) | (pb.max(axis=0) < pa.min(axis=0))
    return not separated.any()


def _points_to_polygon_boundary_m(points: np.ndarray, polygon: np.ndarray) -> float:
    """Smallest distance from any of ``points`` (P, 2) to the edges of ``polygon`` (K, 2)."""
    ex, ey = _edges(polygon).T
    rx = points[:, :1] - polygon[:, 0]  # (P, K): from each edge's start to each point
    ry = points[:, 1:] - polygon[:, 1]
    t = np.clip((rx * ex + ry * ey) / np.maximum(ex * ex + ey * ey, 1e-30), 0.0, 1.0)  # closest on the edge
    return float(np.sqrt(((rx - t * ex) ** 2 + (ry - t * ey) ** 2).min()))


def polygon_distance_m(a: np.ndarray, b: np.ndarray) -> float:
    """Euclidean distance between two convex polygons (K, 2): 0 when they intersect.

    Between disjoint convex polygons the closest pair always has a vertex of one on an edge of the other.
    """
    if polygons_intersect(a, b):
        return 0.0
    return min(_points_to_polygon_boundary_m(a, b), _points_to_polygon_boundary_m(b, a))


def touching_offset_m(fixed: np.ndarray, moving: np.ndarray, direction: np.ndarray,
                      gap_m: float = CONTACT_GAP_M, tolerance_m: float = CONTACT_TOLERANCE_M) -> np.ndarray:
    """Translation (2,) that puts polygon ``moving`` against ``fixed``, coming from ``direction``.

    Bisection on ``s`` of the translation ``t(s) = mean(fixed) - mean(moving) + s * direction`` (the two
    vertex means coincide at s = 0, where the polygons overlap): the smallest ``s`` at which they are
    ``gap_m`` apart, to ``tolerance_m``. Their distance grows with ``s`` past contact (both are convex)
    and at most as fast, so the result leaves a gap in [gap_m, gap_m + tolerance_m].

    Args:
        fixed: (K, 2) polygon on the table, in world x, y.
        moving: (M, 2) polygon of the object to place, relative to its origin.
        direction: (2,) unit vector from ``fixed`` towards where ``moving`` goes.
    """
    start = fixed.mean(axis=0) - moving.mean(axis=0)
    lo, hi = 0.0, _reach_m(fixed) + _reach_m(moving) + gap_m  # hi: no overlap possible, gap >= gap_m
    while hi - lo > tolerance_m:
        mid = 0.5 * (lo + hi)
        if polygon_distance_m(fixed, moving + start + mid * direction) >= gap_m:
            hi = mid
        else:
            lo = mid
    return start + hi * direction


def _reach_m(polygon: np.ndarray) -> float:
    return float(np.linalg.norm(polygon - polygon.mean(axis=0), axis=1).max())


def place_touching(hull: np.ndarray, radius_m: float, placed_hulls: list[np.ndarray],
                   placed_xy_r: list[tuple[float, float, float]], area_radius_m: float, gap_m: float,
                   rng: np.random.Generator, attempts: int = 8) -> tuple[float, float] | None:
    """A centre (x, y) for a new object touching one of the placed objects, or None.

    Each attempt draws a placed object (uniformly) and a direction (uniform angle) and slides the new
    object's hull footprint against that object's (:func:`touching_offset_m`); the position counts when
    the new footprint disc lies inside the placement disc and clear of every other placed disc.

    Args:
        hull: (K, 2) hull footprint of the new object, relative to its origin.
        radius_m: footprint disc radius of the new object (shared/render/placement.py).
        placed_hulls: hull footprints of the placed objects, in world x, y.
        placed_xy_r: their footprint discs (x, y, radius), in the same order.
        area_radius_m: placement disc radius.
        gap_m: clearance from the discs of the objects not touched.
        rng: random generator.
        attempts: neighbour and direction draws before giving up.
    """
    for _ in range(attempts):
        k = int(rng.integers(len(placed_hulls)))
        angle = rng.uniform(0.0, 2 * np.pi)
        x, y = touching_offset_m(placed_hulls[k], hull, np.array([np.cos(angle), np.sin(angle)]))
        others = placed_xy_r[:k] + placed_xy_r[k + 1:]
        if np.hypot(x, y) + radius_m <= area_radius_m and disc_is_clear(x, y, radius_m, others, gap_m):
            return float(x), float(y)
    return None


__all__ = ["CONTACT_GAP_M", "CONTACT_TOLERANCE_M", "hull_footprint_m", "place_touching", "polygon_distance_m",
           "polygons_intersect", "touching_offset_m"]
