"""Exact intersection volume and IoU of two oriented 3D boxes (numba, float64).

CONVENTIONS
- A box is given by its pose ``R_cam_from_obj`` (3, 3), ``t`` (3,) in metres and its extents
  ``size_m = (sx, sy, sz)`` (3,) along the object's X, Y, Z axes: the set
  ``{R @ p + t : |p_i| <= size_i / 2}`` (shared/geometry/boxes.py, docs/conventions.md).
- Volumes are in cubic metres (``*_m3``); the IoU is dimensionless, in [0, 1].

Method (exact up to floating-point rounding; no sampling, no axis-aligned approximation): in box
a's frame, where a is the centred axis-aligned box ``|x_i| <= half_i``, box b is a convex
polyhedron (6 faces, each a polygon of corners listed counter-clockwise seen from outside). It is
clipped by a's 6 face planes one after the other: each face polygon is cut by the plane
(Sutherland-Hodgman), and the points where the faces leave the plane's inner side, in angular
order on the plane, close the cut with a new face. The volume of what is left is the divergence
theorem's sum over its faces, ``sum_f sum_i det(v_0, v_i, v_i+1) / 6``.

Why clipping a polyhedron rather than the convex hull of candidate vertices (the previous method):
qhull alone costs about 70 us a call, which made the sweep of a symmetric object cost hundreds of
milliseconds; the clipped polyhedron costs about 4 us a call, compiled (docs/evaluation.md, "Speed").
It stays watertight under rounding: each vertex is classified once per plane from its own
coordinates, and a crossing point is computed from the edge's inner end, so the two faces that
share an edge get the same point.

Degenerate cases: a box with a zero extent has zero volume, the IoU of two zero-volume boxes is
defined as 0, and boxes that only touch (a face, an edge or a corner in common) give 0: an
intersection whose volume is at most ``1e-12 * extent^3`` (``extent`` its own size), well above the
rounding noise of the sum (``~1e-16 * extent^3``), is flat and counts as none.
"""

from __future__ import annotations

import numba
import numpy as np

from fsnet.shared.geometry.boxes import box_corners_obj

_SIGNS = box_corners_obj(np.array([2.0, 2.0, 2.0]))  # (8, 3) corner signs, conventions order
#: The 12 edges of a box as pairs of corner indices: corners that differ in exactly one sign.
BOX_EDGES = np.array([(i, j) for i in range(8) for j in range(i + 1, 8)
                      if np.count_nonzero(_SIGNS[i] != _SIGNS[j]) == 1])


def _box_faces() -> np.ndarray:
    """(6, 4) corner indices of the faces x-, x+, y-, y+, z-, z+, counter-clockwise seen from outside."""
    faces = []
    for axis in range(3):
        u, v = (axis + 1) % 3, (axis + 2) % 3  # (u, v, axis) is right-handed
        for sign in (-1.0, 1.0):
            ring = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]  # counter-clockwise about +axis
            corners = [int(np.flatnonzero((_SIGNS[:, axis] == sign) & (_SIGNS[:, u] == su) & (_SIGNS[:, v] == sv))[0])
                       for su, sv in ring]
            faces.append(corners if sign > 0 else corners[::-1])
    return np.array(faces, dtype=np.int64)


BOX_FACES = _box_faces()
#: Sizes of the clipping buffers: b's 6 faces plus at most one new face per cut; a convex face gains
#: at most one vertex per cut (4 + 6) and a new face has one per face crossing the plane (at most 11,
#: + 5); twice that leaves room for faces that lie in a cutting plane to within rounding.
_MAX_FACES = 12
_MAX_VERTICES = 32
#: An intersection whose volume is at most this times the cube of its extent is flat: touching boxes.
_FLAT = 1e-12


@numba.njit(cache=True, nogil=True)
def _clipped_volume(half_a, corners_b):  # pragma: no cover - compiled
    """Volume of the box with corners ``corners_b`` (8, 3) clipped to ``|x_i| <= half_a_i``; NaN if a buffer
    overflows (it cannot for convex faces; written scalar by scalar, which keeps the compile short)."""
    verts = np.empty((_MAX_FACES, _MAX_VERTICES, 3))
    counts = np.zeros(_MAX_FACES, np.int64)
    for f in range(6):
        counts[f] = 4
        for i in range(4):
            for k in range(3):
                verts[f, i, k] = corners_b[BOX_FACES[f, i], k]
    n_faces = 6
    ring = np.empty((_MAX_VERTICES, 3))
    exits = np.empty((_MAX_VERTICES, 3))
    angle = np.empty(_MAX_VERTICES)
    order = np.empty(_MAX_VERTICES, np.int64)
    for axis in range(3):
        u, v = (axis + 1) % 3, (axis + 2) % 3  # (u, v, axis) is right-handed
        for side in range(2):
            sign = 2.0 * side - 1.0
            n_exits = 0
            kept = 0
            for f in range(n_faces):
                n = counts[f]
                m = 0
                for i in range(n):
                    if m + 2 > _MAX_VERTICES or n_exits == _MAX_VERTICES:  # this edge writes 2 points at most
                        return np.nan
                    j = (i + 1) % n
                    d_p = sign * verts[f, i, axis] - half_a[axis]
                    d_q = sign * verts[f, j, axis] - half_a[axis]
                    if d_p <= 0.0:
                        for k in range(3):
                            ring[m, k] = verts[f, i, k]
                        m += 1
                    if (d_p <= 0.0) != (d_q <= 0.0):
                        # From the inner end, so that both faces of the edge get the same point.
                        inner, outer = (i, j) if d_p <= 0.0 else (j, i)
                        d_in, d_out = min(d_p, d_q), max(d_p, d_q)
                        s = d_in / (d_in - d_out)
                        for k in range(3):
                            ring[m, k] = verts[f, inner, k] + s * (verts[f, outer, k] - verts[f, inner, k])
                        ring[m, axis] = sign * half_a[axis]  # exactly on the plane, whatever the rounding of s
                        if d_p <= 0.0:
                            for k in range(3):
                                exits[n_exits, k] = ring[m, k]
                            n_exits += 1
                        m += 1
                if m >= 3:
                    counts[kept] = m
                    for i in range(m):
                        for k in range(3):
                            verts[kept, i, k] = ring[i, k]
                    kept += 1
            n_faces = kept
            if n_faces == 0:
                return 0.0
            if n_exits < 3:
                continue
            # The new face: the exit points in angular order about their centroid (the cut is convex),
            # counter-clockwise seen from outside, i.e. about sign * e_axis.
            cu, cv = 0.0, 0.0
            for i in range(n_exits):
                cu += exits[i, u]
                cv += exits[i, v]
            cu, cv = cu / n_exits, cv / n_exits
            for i in range(n_exits):
                a = sign * np.arctan2(exits[i, v] - cv, exits[i, u] - cu)
                j = i
                while j > 0 and angle[j - 1] > a:  # insertion sort: a dozen points at most
                    angle[j], order[j] = angle[j - 1], order[j - 1]
                    j -= 1
                angle[j], order[j] = a, i
            for i in range(n_exits):
                for k in range(3):
                    verts[n_faces, i, k] = exits[order[i], k]
            counts[n_faces] = n_exits
            n_faces += 1
    # Divergence theorem, from a vertex: the terms stay of the order of the intersection.
    o0, o1, o2 = verts[0, 0, 0], verts[0, 0, 1], verts[0, 0, 2]
    six_volume = 0.0
    reach = 0.0  # how far the vertices are from o (max norm): the rounding noise is ~ eps * reach^3
    for f in range(n_faces):
        a0, a1, a2 = verts[f, 0, 0] - o0, verts[f, 0, 1] - o1, verts[f, 0, 2] - o2
        reach = max(reach, abs(a0), abs(a1), abs(a2))
        for i in range(1, counts[f] - 1):
            b0, b1, b2 = verts[f, i, 0] - o0, verts[f, i, 1] - o1, verts[f, i, 2] - o2
            c0, c1, c2 = verts[f, i + 1, 0] - o0, verts[f, i + 1, 1] - o1, verts[f, i + 1, 2] - o2
            six_volume += a0 * (b1 * c2 - b2 * c1) - a1 * (b0 * c2 - b2 * c0) + a2 * (b0 * c1 - b1 * c0)
    return six_volume / 6.0 if six_volume > _FLAT * reach**3 else 0.0


@numba.njit(cache=True, nogil=True)
def intersection_volume_kernel(rotation_a, translation_a_m, size_a_m, rotation_b, translation_b_m, size_b_m
                               ):  # pragma: no cover - compiled
    """:func:`box_intersection_volume_m3` on contiguous float64 arrays, callable from compiled code."""
    half_a, half_b = np.empty(3), np.empty(3)
    centre_b_in_a = np.zeros(3)
    rot_b_in_a = np.zeros((3, 3))
    for i in range(3):
        half_a[i], half_b[i] = size_a_m[i] / 2.0, size_b_m[i] / 2.0
        if half_a[i] <= 0.0 or half_b[i] <= 0.0:
            return 0.0
        # Work in box a's frame: its faces are then exact planes, and coordinates stay of the order of the boxes.
        for j in range(3):
            centre_b_in_a[i] += rotation_a[j, i] * (translation_b_m[j] - translation_a_m[j])
            for k in range(3):
                rot_b_in_a[i, j] += rotation_a[k, i] * rotation_b[k, j]
    radius_a = np.sqrt(half_a[0] ** 2 + half_a[1] ** 2 + half_a[2] ** 2)
    radius_b = np.sqrt(half_b[0] ** 2 + half_b[1] ** 2 + half_b[2] ** 2)
    if np.sqrt(centre_b_in_a[0] ** 2 + centre_b_in_a[1] ** 2 + centre_b_in_a[2] ** 2) > radius_a + radius_b:
        return 0.0  # the bounding spheres are disjoint
    corners_b = np.empty((8, 3))
    for c in range(8):
        for i in range(3):
            corners_b[c, i] = centre_b_in_a[i]
            for j in range(3):
                corners_b[c, i] += rot_b_in_a[i, j] * (_SIGNS[c, j] * half_b[j])
    return _clipped_volume(half_a, corners_b)


@numba.njit(cache=True, nogil=True)
def iou_kernel(rotation_a, translation_a_m, size_a_m, rotation_b, translation_b_m, size_b_m
               ):  # pragma: no cover - compiled
    """:func:`box_iou_3d` on contiguous float64 arrays (NaN on a buffer overflow), callable from compiled code."""
    inter = intersection_volume_kernel(rotation_a, translation_a_m, size_a_m, rotation_b, translation_b_m, size_b_m)
    union = (size_a_m[0] * size_a_m[1] * size_a_m[2] + size_b_m[0] * size_b_m[1] * size_b_m[2]) - inter
    if union <= 0.0:
        return 0.0
    return min(max(inter / union, 0.0), 1.0) if inter == inter else inter


def _f64(x: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=np.float64)


def checked(value: float) -> float:
    """A kernel's result, or the error of a clipping buffer overflow (NaN), which no convex input reaches."""
    if value != value:
        raise RuntimeError("exact box IoU: a clipping buffer overflowed; please report the boxes")
    return float(value)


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
    return checked(intersection_volume_kernel(_f64(rotation_a), _f64(translation_a_m), _f64(size_a_m),
                                              _f64(rotation_b), _f64(translation_b_m), _f64(size_b_m)))


def box_iou_3d(rotation_a: np.ndarray, translation_a_m: np.ndarray, size_a_m: np.ndarray,
               rotation_b: np.ndarray, translation_b_m: np.ndarray, size_b_m: np.ndarray) -> float:
    """Exact 3D IoU of two oriented boxes: ``V(a & b) / (V(a) + V(b) - V(a & b))``, in [0, 1].

    Arguments as in :func:`box_intersection_volume_m3`. Returns 0 when both boxes have zero volume.
    """
    return checked(iou_kernel(_f64(rotation_a), _f64(translation_a_m), _f64(size_a_m),
                              _f64(rotation_b), _f64(translation_b_m), _f64(size_b_m)))
