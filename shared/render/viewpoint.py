"""Camera and light poses that look at a point.

CONVENTIONS
- World frame of shared/render/scene.py: +Z up, metres.
- Cameras follow OpenCV (x right, y down, z forward); ``look_at_T_world_from_cam`` returns
  ``T_world_from_cam`` with +z toward the target and the image's "up" (-y) toward world +Z.
- pyrender lights shine along their local -Z axis; ``aim_T_world_from_light`` builds such a pose.
"""

from __future__ import annotations

import numpy as np

from fsnet.shared.geometry.rotations import axis_angle_to_matrix
from fsnet.shared.geometry.transforms import make_transform

_UP = np.array([0.0, 0.0, 1.0])


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _side_axis(forward: np.ndarray) -> np.ndarray:
    """A unit vector perpendicular to ``forward`` and to world up (any horizontal one if vertical)."""
    side = np.cross(forward, _UP)
    if np.linalg.norm(side) < 1e-9:
        side = np.array([1.0, 0.0, 0.0])
    return _unit(side)


def look_at_T_world_from_cam(eye_m: np.ndarray, target_m: np.ndarray, roll_rad: float = 0.0) -> np.ndarray:
    """OpenCV camera pose (4, 4) at ``eye_m`` (3,) looking at ``target_m`` (3,), rolled about its z axis."""
    z = _unit(np.asarray(target_m, float) - np.asarray(eye_m, float))
    x = _side_axis(z)
    y = np.cross(z, x)
    R = np.stack([x, y, z], axis=1) @ axis_angle_to_matrix(np.array([0.0, 0.0, roll_rad]))
    return make_transform(R, eye_m)


def aim_T_world_from_light(position_m: np.ndarray, target_m: np.ndarray) -> np.ndarray:
    """Light pose (4, 4) at ``position_m`` whose -Z axis points at ``target_m``."""
    minus_z = _unit(np.asarray(target_m, float) - np.asarray(position_m, float))
    z = -minus_z
    x = _side_axis(z)
    return make_transform(np.stack([x, np.cross(z, x), z], axis=1), position_m)


def spherical_offset_m(distance_m: float, elevation_rad: float, azimuth_rad: float) -> np.ndarray:
    """(3,) offset at ``distance_m``, ``elevation_rad`` above the table plane, ``azimuth_rad`` from +X."""
    c = np.cos(elevation_rad)
    return distance_m * np.array([c * np.cos(azimuth_rad), c * np.sin(azimuth_rad), np.sin(elevation_rad)])


__all__ = ["aim_T_world_from_light", "look_at_T_world_from_cam", "spherical_offset_m"]
