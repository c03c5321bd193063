"""Standing objects on the table: rest orientation, rest height and non-overlapping footprints.

CONVENTIONS
- World frame of shared/render/scene.py: +Z up, table top at z = 0, metres.
- An object's canonical +Y axis is its up axis (docs/conventions.md). Upright means the
  canonical +Y axis along world +Z.
- A footprint is a disc in the table plane, centred below the object's box centre, that
  contains the object's whole box seen from above.
"""

from __future__ import annotations

import numpy as np
import trimesh

from fsnet.shared.geometry.boxes import box_corners_obj
from fsnet.shared.geometry.rotations import axis_angle_to_matrix

#: Canonical frame (+Y up) to world (+Z up): object Y -> world Z, object Z -> world -Y.
R_WORLD_FROM_UPRIGHT = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def about_vertical(yaw_rad: float) -> np.ndarray:
    """(3, 3) rotation by ``yaw_rad`` about world +Z: a heading on the table."""
    return axis_angle_to_matrix(np.array([0.0, 0.0, yaw_rad]))


def rest_rotation(yaw_rad: float, tilt_axis_rad: float = 0.0, tilt_rad: float = 0.0) -> np.ndarray:
    """``R_world_from_obj`` (3, 3): upright, turned by ``yaw_rad`` about world Z, then tilted.

    The tilt turns by ``tilt_rad`` about the horizontal axis at angle ``tilt_axis_rad`` from world X.
    """
    R = about_vertical(yaw_rad) @ R_WORLD_FROM_UPRIGHT
    if tilt_rad:
        axis = np.array([np.cos(tilt_axis_rad), np.sin(tilt_axis_rad), 0.0])
        R = axis_angle_to_matrix(axis * tilt_rad) @ R
    return R


def stable_rotations(mesh: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray]:
    """The mesh's stable resting orientations on the table and how likely each is.

    From trimesh's ``compute_stable_poses`` (the faces of the convex hull the centre of mass falls
    inside, each with the chance that the object, dropped in a random orientation, comes to rest on
    it). Returns (P, 3, 3) ``R_world_from_obj`` with the support face on the table (turn them about
    world Z for a heading) and (P,) probabilities that sum to 1; P = 0 when trimesh finds none.
    """
    transforms, probabilities = trimesh.poses.compute_stable_poses(mesh)
    probabilities = np.asarray(probabilities, dtype=np.float64)
    if not len(probabilities) or not probabilities.sum() > 0:
        return np.zeros((0, 3, 3)), np.zeros(0)  # none found (an odd user mesh): the caller stands it upright
    return np.asarray(transforms)[:, :3, :3], probabilities / probabilities.sum()


def rest_height_m(vertices_obj_m: np.ndarray, R_world_from_obj: np.ndarray) -> float:
    """Height of the object origin above the table when its lowest vertex touches it.

    Args:
        vertices_obj_m: (N, 3) mesh vertices in the object frame.
        R_world_from_obj: (3, 3) orientation on the table.
    """
    return float(-(vertices_obj_m @ R_world_from_obj[2]).min())


def footprint_radius_m(size_m: np.ndarray, R_world_from_obj: np.ndarray) -> float:
    """Radius of the smallest origin-centred disc containing the box's projection on the table."""
    corners = box_corners_obj(size_m) @ R_world_from_obj.T
    return float(np.hypot(corners[:, 0], corners[:, 1]).max())


def place_footprint(radius_m: float, placed_xy_r: list[tuple[float, float, float]], area_radius_m: float,
                    gap_m: float, rng: np.random.Generator, attempts: int = 40) -> tuple[float, float] | None:
    """A centre (x, y) for a disc of ``radius_m`` inside the placement disc, clear of the placed discs.

    Args:
        radius_m: footprint radius of the new object.
        placed_xy_r: (x, y, radius) of discs already on the table.
        area_radius_m: the whole footprint must lie inside this disc around the origin.
        gap_m: minimum clearance between footprints.
        rng: random generator (uniform positions over the allowed disc).
        attempts: rejection-sampling attempts before giving up.
    Returns:
        The centre, or None when no clear position was found.
    """
    free = area_radius_m - radius_m
    if free < 0:
        return None
    for _ in range(attempts):
        r = free * np.sqrt(rng.random())
        a = rng.uniform(0.0, 2 * np.pi)
        x, y = r * np.cos(a), r * np.sin(a)
        if disc_is_clear(x, y, radius_m, placed_xy_r, gap_m):
            return float(x), float(y)
    return None


def disc_is_clear(x: float, y: float, radius_m: float, placed_xy_r: list[tuple[float, float, float]],
                  gap_m: float) -> bool:
    """Whether the disc of ``radius_m`` at (x, y) is at least ``gap_m`` from every placed disc (x, y, radius)."""
    return all(np.hypot(x - px, y - py) >= radius_m + pr + gap_m for px, py, pr in placed_xy_r)


__all__ = ["R_WORLD_FROM_UPRIGHT", "disc_is_clear", "footprint_radius_m", "place_footprint", "rest_height_m",
           "rest_rotation"]
