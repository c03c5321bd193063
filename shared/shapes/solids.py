"""Prisms and lofts of convex polygons with rounded corners, frames (rings), and tubes swept along planar curves.

CONVENTIONS
- Polygons are (M, 2) float64 metres, convex, counter-clockwise in their (a, b) plane.
- A prism extruded along axis c lies in the cyclic frame (a, b, c): along "z" the polygon is
  in (x, y), along "x" it is in (y, z), along "y" it is in (z, x); these are proper
  rotations of each other, so every prism is wound outward.
- A tube's centreline lies in the X-Y plane (z = 0); its cross-section spans the in-plane
  normal and +Z.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np

from fsnet.shared.shapes.parts import Part

_CYCLIC_AXES = {"z": (0, 1, 2), "x": (1, 2, 0), "y": (2, 0, 1)}


def rounded_polygon(polygon: np.ndarray, radius_m: float, arc_points: int = 5) -> np.ndarray:
    """Replace each corner of a convex CCW polygon by a circular arc of up to ``radius_m``.

    The radius shrinks at a corner where it would use more than 45% of an adjacent edge,
    so short edges never fold over. Returns (M * arc_points, 2) CCW points.
    """
    poly = np.asarray(polygon, dtype=np.float64)
    out = []
    for i, vertex in enumerate(poly):
        prev_v, next_v = poly[i - 1], poly[(i + 1) % len(poly)]
        to_prev, to_next = prev_v - vertex, next_v - vertex
        len_prev, len_next = np.linalg.norm(to_prev), np.linalg.norm(to_next)
        d1, d2 = to_prev / len_prev, to_next / len_next
        half_angle = 0.5 * np.arccos(np.clip(d1 @ d2, -1.0, 1.0))
        tangent_m = min(radius_m / np.tan(half_angle), 0.45 * min(len_prev, len_next))
        r = tangent_m * np.tan(half_angle)
        if r <= 1e-9:
            out.append(vertex[None])
            continue
        bisector = (d1 + d2) / np.linalg.norm(d1 + d2)
        centre = vertex + bisector * (r / np.sin(half_angle))
        start, end = vertex + d1 * tangent_m - centre, vertex + d2 * tangent_m - centre
        a0, a1 = np.arctan2(start[1], start[0]), np.arctan2(end[1], end[0])
        a1 = a0 + np.mod(a1 - a0, 2.0 * np.pi)
        angle = np.linspace(a0, a1, arc_points)
        out.append(centre + r * np.stack([np.cos(angle), np.sin(angle)], axis=1))
    return np.concatenate(out)


def counter_clockwise(polygon: np.ndarray) -> np.ndarray:
    """The polygon (M, 2) in counter-clockwise order (reversed if its signed area is negative)."""
    poly = np.asarray(polygon, dtype=np.float64)
    a, b = poly[:, 0], poly[:, 1]
    signed_area = 0.5 * np.sum(a * np.roll(b, -1) - np.roll(a, -1) * b)
    return poly if signed_area > 0.0 else poly[::-1].copy()


def regular_polygon(radius_m: float, sides: int, center: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """(sides, 2) CCW vertices of a regular polygon inscribed in a circle of ``radius_m``."""
    angle = 2.0 * np.pi * np.arange(sides) / sides
    return np.stack([center[0] + radius_m * np.cos(angle), center[1] + radius_m * np.sin(angle)], axis=1)


def rectangle(width_m: float, height_m: float, center: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """(4, 2) CCW corners of an axis-aligned rectangle in the (a, b) plane."""
    hw, hh = width_m / 2.0, height_m / 2.0
    cx, cy = center
    return np.array([[cx - hw, cy - hh], [cx + hw, cy - hh], [cx + hw, cy + hh], [cx - hw, cy + hh]])


def extrude_convex(polygon: np.ndarray, start_m: float, end_m: float, axis: Literal["x", "y", "z"]) -> Part:
    """A closed prism of a convex CCW polygon from ``start_m`` to ``end_m`` (> start) along ``axis``.

    The caps are fans around the polygon's mean point, which lies inside a convex polygon.
    """
    if end_m <= start_m:
        raise ValueError(f"extrusion needs end_m > start_m, got {start_m} .. {end_m}")
    return loft_convex([polygon, polygon], [start_m, end_m], axis)


def loft_convex(sections: Sequence[np.ndarray], stations_m: Sequence[float], axis: Literal["x", "y", "z"]) -> Part:
    """A closed solid through K >= 2 cross-sections at increasing stations along ``axis``.

    Every section is an (M, 2) polygon with the same M, counter-clockwise in the cyclic frame of
    ``axis`` and star-shaped about its mean point (convex is enough); point k of one section is
    joined to point k of the next, so the sections should be alike (rounded rectangles of one
    ``arc_points``, say). The end caps are fans around the mean points of the first and last section.
    """
    polys = [np.asarray(p, dtype=np.float64) for p in sections]
    stations = np.asarray(stations_m, dtype=np.float64)
    m = len(polys[0])
    if len(polys) < 2 or len(polys) != len(stations) or any(p.shape != (m, 2) for p in polys):
        raise ValueError("a loft needs K >= 2 sections of the same (M, 2) shape, one per station")
    if np.any(np.diff(stations) <= 0.0):
        raise ValueError(f"loft stations must increase strictly, got {stations}")
    k_count = len(polys)
    rings = np.concatenate([np.column_stack([p, np.full(m, c)]) for p, c in zip(polys, stations, strict=True)])
    centres = np.array([[*polys[0].mean(axis=0), stations[0]], [*polys[-1].mean(axis=0), stations[-1]]])
    local = np.concatenate([rings, centres])
    j = np.arange(m)
    j_next = (j + 1) % m
    faces = []
    for k in range(k_count - 1):
        a, a_next = k * m + j, k * m + j_next
        faces += [np.stack([a, a_next, a_next + m], axis=1), np.stack([a, a_next + m, a + m], axis=1)]
    last = (k_count - 1) * m
    faces += [np.stack([np.full(m, k_count * m), j_next, j], axis=1),
              np.stack([np.full(m, k_count * m + 1), last + j, last + j_next], axis=1)]
    vertices = np.empty_like(local)
    vertices[:, list(_CYCLIC_AXES[axis])] = local
    return Part(vertices, np.concatenate(faces).astype(np.int64))


def frame_prism(outer: np.ndarray, inner: np.ndarray, start_m: float, end_m: float,
                axis: Literal["x", "y", "z"]) -> Part:
    """A closed ring (a picture frame) between two CCW polygons, from ``start_m`` to ``end_m`` along ``axis``.

    ``outer`` and ``inner`` are (M, 2) with the same M, point k of one facing point k of the other
    (rounded rectangles of one ``arc_points``), ``inner`` strictly inside ``outer``. The result is one
    watertight solid with a hole through it: a bezel round a display, a deck round a keyboard.
    """
    if end_m <= start_m:
        raise ValueError(f"a frame needs end_m > start_m, got {start_m} .. {end_m}")
    out_p, in_p = np.asarray(outer, dtype=np.float64), np.asarray(inner, dtype=np.float64)
    m = len(out_p)
    if out_p.shape != (m, 2) or in_p.shape != (m, 2):
        raise ValueError("a frame needs outer and inner polygons of the same (M, 2) shape")
    local = np.concatenate([np.column_stack([poly, np.full(m, c)])
                            for poly in (out_p, in_p) for c in (start_m, end_m)])
    j = np.arange(m)
    j_next = (j + 1) % m
    ob, ot, ib, it = j, j + m, j + 2 * m, j + 3 * m
    ob_n, ot_n, ib_n, it_n = j_next, j_next + m, j_next + 2 * m, j_next + 3 * m
    faces = np.concatenate([
        np.stack([ob, ob_n, ot_n], axis=1), np.stack([ob, ot_n, ot], axis=1),  # outer wall, outward
        np.stack([ib, it_n, ib_n], axis=1), np.stack([ib, it, it_n], axis=1),  # inner wall, into the hole
        np.stack([ot, ot_n, it_n], axis=1), np.stack([ot, it_n, it], axis=1),  # end face, toward +axis
        np.stack([ob, ib_n, ob_n], axis=1), np.stack([ob, ib, ib_n], axis=1),  # start face, toward -axis
    ])
    vertices = np.empty_like(local)
    vertices[:, list(_CYCLIC_AXES[axis])] = local
    return Part(vertices, faces.astype(np.int64))


def rounded_rectangle(width_m: float, height_m: float, radius_m: float, center: tuple[float, float] = (0.0, 0.0),
                      arc_points: int = 5) -> np.ndarray:
    """(4 arc_points, 2) CCW rounded rectangle; the same point count for every size (for lofts and frames)."""
    radius = float(np.clip(radius_m, 1e-5, 0.45 * min(width_m, height_m)))
    return rounded_polygon(rectangle(width_m, height_m, center), radius, arc_points)


def sweep_tube(centerline_xy: np.ndarray, half_width_m: float, half_depth_m: float, sides: int,
               roundness: float = 2.0) -> Part:
    """A closed tube along a planar open curve, capped flat at both ends.

    Args:
        centerline_xy: (K, 2) float64 metres, points of the curve in the X-Y plane.
        half_width_m: half the cross-section in the plane of the curve (along its normal).
        half_depth_m: half the cross-section along +Z.
        sides: points around the cross-section.
        roundness: superellipse exponent of the cross-section; 2 is an ellipse, larger is
            squarer.

    The caller keeps the curve's radius of curvature above ``half_width_m`` everywhere, or
    the tube folds through itself on the inside of a bend.
    """
    curve = np.column_stack([np.asarray(centerline_xy, dtype=np.float64), np.zeros(len(centerline_xy))])
    tangent = np.gradient(curve, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    normal = np.cross([0.0, 0.0, 1.0], tangent)
    psi = 2.0 * np.pi * np.arange(sides) / sides
    cos_p, sin_p = np.cos(psi), np.sin(psi)
    exponent = 2.0 / roundness
    across = half_width_m * np.sign(cos_p) * np.abs(cos_p) ** exponent
    along_z = half_depth_m * np.sign(sin_p) * np.abs(sin_p) ** exponent
    rings = (curve[:, None, :] + across[None, :, None] * normal[:, None, :]
             + along_z[None, :, None] * np.array([0.0, 0.0, 1.0]))
    k_count = len(curve)
    vertices = np.concatenate([rings.reshape(-1, 3), curve[[0, -1]]])
    start_centre, end_centre = k_count * sides, k_count * sides + 1

    m = np.arange(sides)
    m_next = (m + 1) % sides
    faces = []
    for k in range(k_count - 1):
        a, a_next = k * sides + m, k * sides + m_next
        b, b_next = a + sides, a_next + sides
        faces.append(np.stack([a, a_next, b_next], axis=1))
        faces.append(np.stack([a, b_next, b], axis=1))
    last = (k_count - 1) * sides
    faces.append(np.stack([np.full(sides, start_centre), m_next, m], axis=1))
    faces.append(np.stack([np.full(sides, end_centre), last + m, last + m_next], axis=1))
    return Part(vertices, np.concatenate(faces).astype(np.int64))


def min_curvature_radius_m(curve_xy: np.ndarray) -> float:
    """The smallest radius of curvature (metres) along a sampled planar curve (K >= 3, 2)."""
    c = np.asarray(curve_xy, dtype=np.float64)
    a, b, d = c[:-2], c[1:-1], c[2:]
    ab, bd, ad = np.linalg.norm(b - a, axis=1), np.linalg.norm(d - b, axis=1), np.linalg.norm(d - a, axis=1)
    cross = np.abs((b - a)[:, 0] * (d - a)[:, 1] - (b - a)[:, 1] * (d - a)[:, 0])
    # Circumradius of each consecutive point triple: R = |ab| |bd| |ad| / (2 |cross|).
    with np.errstate(divide="ignore"):
        radius = ab * bd * ad / (2.0 * cross)
    return float(np.min(radius))
