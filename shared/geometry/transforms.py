"""Rigid transforms as 4x4 homogeneous matrices (NumPy, float64).

CONVENTIONS
- ``T_a_from_b`` maps points expressed in frame b to frame a: ``p_a = T_a_from_b @ [p_b; 1]``.
  Composition reads right to left: ``T_a_from_c = T_a_from_b @ T_b_from_c``.
- An object pose is ``T_cam_from_obj``: ``p_cam = R @ p_obj + t`` with ``t`` in metres.
"""

from __future__ import annotations

import numpy as np


def make_transform(rotation: np.ndarray, translation_m: np.ndarray) -> np.ndarray:
    """``T`` (..., 4, 4) from ``R`` (..., 3, 3) and ``t`` (..., 3)."""
    R = np.asarray(rotation, dtype=np.float64)
    t = np.asarray(translation_m, dtype=np.float64)
    T = np.zeros(R.shape[:-2] + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def invert_transform(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform without a general matrix inverse: (..., 4, 4)."""
    T = np.asarray(T, dtype=np.float64)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    return make_transform(Rt, -(Rt @ T[..., :3, 3:4])[..., 0])


def transform_points(T_a_from_b: np.ndarray, points_b: np.ndarray) -> np.ndarray:
    """Apply ``T_a_from_b`` (4, 4) to points (N, 3) in frame b -> (N, 3) in frame a."""
    T = np.asarray(T_a_from_b, dtype=np.float64)
    p = np.asarray(points_b, dtype=np.float64)
    return p @ T[:3, :3].T + T[:3, 3]
