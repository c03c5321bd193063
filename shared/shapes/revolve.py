"""Solids of revolution about +Y from 2D profiles, and the profile pieces the families draw with.

CONVENTIONS
- A profile is a polyline of (r, y) points, (P, 2) float64 metres, r >= 0 the distance from
  the Y axis. It runs from a point on the axis (r = 0) to another point on the axis and
  traces the boundary of the solid's cross-section counter-clockwise (material on the
  left when walking along it, with r to the right and y up): bottom outward, up the outside,
  back toward the axis over the top. Only the two end points may lie on the axis.
- A profile point (r, y) at angle theta becomes the 3D point (r cos theta, y, r sin theta);
  theta = 0 is +X. With the counter-clockwise profile this winds every face outward.
"""

from __future__ import annotations

import numpy as np

from fsnet.shared.shapes.parts import Part

#: Points on a profile closer than this (metres) are merged; they would make degenerate faces.
_MERGE_TOL_M = 1e-7


def revolve_profile(profile_ry: np.ndarray, segments: int) -> Part:
    """Spin a profile about +Y into a closed surface.

    Args:
        profile_ry: (P, 2) float64 (r, y) metres, as in the module CONVENTIONS.
        segments: number of angular steps (>= 3).

    Returns:
        A closed part with ``segments`` vertices per off-axis profile point and one pole
        vertex for each end on the axis.
    """
    profile = clean_profile(profile_ry)
    if profile[0, 0] != 0.0 or profile[-1, 0] != 0.0:
        raise ValueError("a revolved profile must start and end on the axis (r = 0)")
    if np.any(profile[1:-1, 0] <= 0.0):
        raise ValueError("only the end points of a revolved profile may lie on the axis")
    theta = 2.0 * np.pi * np.arange(segments) / segments
    cos_t, sin_t = np.cos(theta), np.sin(theta)
    rings = profile[1:-1]
    ring_vertices = np.stack([rings[:, :1] * cos_t, np.repeat(rings[:, 1:2], segments, axis=1),
                              rings[:, :1] * sin_t], axis=-1).reshape(-1, 3)
    n_rings = len(rings)
    bottom_pole = n_rings * segments
    top_pole = bottom_pole + 1
    vertices = np.concatenate([ring_vertices, [[0.0, profile[0, 1], 0.0], [0.0, profile[-1, 1], 0.0]]])

    j = np.arange(segments)
    j_next = (j + 1) % segments
    faces = [np.stack([np.full(segments, bottom_pole), j, j_next], axis=1)]
    for i in range(n_rings - 1):
        a, b = i * segments + j, (i + 1) * segments + j
        a_next, b_next = i * segments + j_next, (i + 1) * segments + j_next
        faces.append(np.stack([a, b, b_next], axis=1))
        faces.append(np.stack([a, b_next, a_next], axis=1))
    last = (n_rings - 1) * segments
    faces.append(np.stack([last + j, np.full(segments, top_pole), last + j_next], axis=1))
    return Part(vertices, np.concatenate(faces).astype(np.int64))


def clean_profile(profile_ry: np.ndarray) -> np.ndarray:
    """The profile without consecutive duplicate points, checked for shape and finiteness."""
    profile = np.asarray(profile_ry, dtype=np.float64)
    if profile.ndim != 2 or profile.shape[1] != 2 or len(profile) < 3:
        raise ValueError(f"a profile must be (P >= 3, 2) (r, y) points, got shape {profile.shape}")
    if not np.all(np.isfinite(profile)) or np.any(profile[:, 0] < 0.0):
        raise ValueError("a profile must hold finite points with r >= 0")
    step = np.linalg.norm(np.diff(profile, axis=0), axis=1)
    keep = np.concatenate([[True], step > _MERGE_TOL_M])
    return profile[keep]


def arc(center_ry: tuple[float, float], radius_m: float, start_rad: float, end_rad: float,
        points: int) -> np.ndarray:
    """(points, 2) points on a circular arc in the (r, y) plane, angles from +r toward +y."""
    angle = np.linspace(start_rad, end_rad, points)
    return np.stack([center_ry[0] + radius_m * np.cos(angle), center_ry[1] + radius_m * np.sin(angle)], axis=1)


def smooth_step(t: np.ndarray, sharpness: float = 1.0) -> np.ndarray:
    """A monotone 0 -> 1 blend on t in [0, 1] with zero slope at both ends.

    ``sharpness`` > 1 squeezes the transition toward the middle (a steeper shoulder),
    < 1 spreads it out.
    """
    t = np.clip(t, 0.0, 1.0)
    s = t * t * (3.0 - 2.0 * t)
    if sharpness == 1.0:
        return s
    # A symmetric power on each half keeps the blend monotone, with slope 0 at both ends.
    lower = 0.5 * (2.0 * s) ** sharpness
    upper = 1.0 - 0.5 * (2.0 * (1.0 - s)) ** sharpness
    return np.where(s < 0.5, lower, upper)
