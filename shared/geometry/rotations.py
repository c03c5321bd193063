"""Rotation matrices and their conversions (NumPy, float64).

CONVENTIONS
- Column vectors: a rotation acts as ``p_cam = R @ p_obj``. The columns of ``R`` are the
  object's X, Y, Z axes expressed in the camera frame.
- Rotation matrices are proper: orthonormal with det = +1. Shapes are ``(..., 3, 3)``.
- Quaternions are ordered x, y, z, w (ROS / scipy order) and named ``quaternion_xyzw``.
  They appear only at the edges (messages, files); the code works with matrices.
  ``matrix_to_quaternion_xyzw`` returns the representative with w >= 0.
- Axis-angle vectors are ``axis * angle`` with the angle in radians, shape ``(..., 3)``.
- The 6D representation (Zhou et al., CVPR 2019) is the first two columns of ``R``,
  concatenated: ``(R[:, 0], R[:, 1])``, shape ``(..., 6)``.
- Angles in function names carry their unit: ``*_deg`` or ``*_rad``.
"""

from __future__ import annotations

import numpy as np

_EPS = 1e-12


def _as_float64(x: np.ndarray) -> np.ndarray:
    return np.asarray(x, dtype=np.float64)


def quaternion_xyzw_to_matrix(quaternion_xyzw: np.ndarray) -> np.ndarray:
    """Rotation matrices from quaternions (x, y, z, w); the input need not be unit length.

    Args:
        quaternion_xyzw: (..., 4).
    Returns:
        (..., 3, 3) proper rotation matrices.
    Raises:
        ValueError: if a quaternion has (near) zero norm.
    """
    q = _as_float64(quaternion_xyzw)
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(norm < _EPS):
        raise ValueError("quaternion_xyzw has zero norm")
    x, y, z, w = np.moveaxis(q / norm, -1, 0)
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def matrix_to_quaternion_xyzw(rotation: np.ndarray) -> np.ndarray:
    """Quaternions (x, y, z, w) with w >= 0 from rotation matrices (..., 3, 3) -> (..., 4).

    Uses the largest-diagonal branch for each matrix, which is stable for every angle.
    """
    R = _as_float64(rotation)
    batch = R.shape[:-2]
    R = R.reshape(-1, 3, 3)
    out = np.empty((R.shape[0], 4))
    trace = np.trace(R, axis1=-2, axis2=-1)
    diag = np.diagonal(R, axis1=-2, axis2=-1)
    # Candidates: 4*w^2, 4*x^2, 4*y^2, 4*z^2 (each from the trace and one diagonal entry).
    cand = np.stack([1 + trace, 1 + 2 * diag[:, 0] - trace, 1 + 2 * diag[:, 1] - trace,
                     1 + 2 * diag[:, 2] - trace], axis=-1)
    best = np.argmax(cand, axis=-1)
    for i in range(R.shape[0]):
        m = R[i]
        s = 2.0 * np.sqrt(max(cand[i, best[i]], _EPS))
        if best[i] == 0:
            q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4]
        elif best[i] == 1:
            q = [s / 4, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
        elif best[i] == 2:
            q = [(m[0, 1] + m[1, 0]) / s, s / 4, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
        else:
            q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, s / 4, (m[1, 0] - m[0, 1]) / s]
        out[i] = q
    out /= np.linalg.norm(out, axis=-1, keepdims=True)
    out[out[:, 3] < 0] *= -1
    return out.reshape(*batch, 4)


def _skew(v: np.ndarray) -> np.ndarray:
    zero = np.zeros_like(v[..., 0])
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    return np.stack([np.stack([zero, -z, y], -1), np.stack([z, zero, -x], -1),
                     np.stack([-y, x, zero], -1)], -2)


def axis_angle_to_matrix(axis_angle_rad: np.ndarray) -> np.ndarray:
    """Rodrigues' formula: axis-angle vectors (..., 3), angle = norm in radians -> (..., 3, 3)."""
    v = _as_float64(axis_angle_rad)
    angle = np.linalg.norm(v, axis=-1)[..., None, None]
    K = _skew(v)
    # sin(a)/a and (1-cos(a))/a^2 with their Taylor limits near zero.
    small = angle < 1e-8
    safe = np.where(small, 1.0, angle)
    a = np.where(small, 1.0 - angle**2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - angle**2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    return np.eye(3) + a * K + b * (K @ K)


def matrix_to_axis_angle(rotation: np.ndarray) -> np.ndarray:
    """Axis-angle vectors (..., 3) with angle in [0, pi] from rotation matrices (..., 3, 3)."""
    q = matrix_to_quaternion_xyzw(rotation)
    xyz, w = q[..., :3], q[..., 3]
    s = np.linalg.norm(xyz, axis=-1)
    angle = 2.0 * np.arctan2(s, w)
    # angle / sin(angle / 2) tends to 2 as the angle tends to zero.
    scale = np.where(s < 1e-12, 2.0, angle / np.where(s < 1e-12, 1.0, s))
    return xyz * scale[..., None]


def rotation_6d_to_matrix(rotation_6d: np.ndarray) -> np.ndarray:
    """Gram-Schmidt of the two predicted columns (..., 6) -> proper rotations (..., 3, 3)."""
    d6 = _as_float64(rotation_6d)
    a1, a2 = d6[..., :3], d6[..., 3:]
    b1 = a1 / np.linalg.norm(a1, axis=-1, keepdims=True)
    a2 = a2 - np.sum(b1 * a2, axis=-1, keepdims=True) * b1
    b2 = a2 / np.linalg.norm(a2, axis=-1, keepdims=True)
    b3 = np.cross(b1, b2)
    return np.stack([b1, b2, b3], axis=-1)


def matrix_to_rotation_6d(rotation: np.ndarray) -> np.ndarray:
    """First two columns of ``R`` concatenated: (..., 3, 3) -> (..., 6)."""
    R = _as_float64(rotation)
    return np.concatenate([R[..., :, 0], R[..., :, 1]], axis=-1)


def rotation_from_vectors(vectors_obj: np.ndarray, vectors_cam: np.ndarray,
                          weights: np.ndarray | None = None) -> np.ndarray:
    """Orthogonal Procrustes: the rotation that best maps object-frame vectors onto camera-frame ones.

    Solves ``argmin_R sum_k w_k |R @ a_k - b_k|^2`` over proper rotations by SVD (Kabsch,
    no translation). It never assumes the observed vectors are orthogonal or unit length.
    With a single vector pair (a symmetric object) the result is the smallest rotation that
    aligns ``a`` with ``b``: the rotation about that axis is undefined and chosen minimal.

    Args:
        vectors_obj: (..., K, 3) canonical vectors in the object frame.
        vectors_cam: (..., K, 3) the same vectors observed in the camera frame.
        weights: optional (..., K) non-negative weights.
    Returns:
        (..., 3, 3) proper rotations ``R_cam_from_obj``.
    """
    a = _as_float64(vectors_obj)
    b = _as_float64(vectors_cam)
    if a.shape[-2] == 1:
        return rotation_aligning(a[..., 0, :], b[..., 0, :])
    w = np.ones(a.shape[:-1]) if weights is None else _as_float64(weights)
    H = np.einsum("...k,...ki,...kj->...ij", w, b, a)  # sum_k w b a^T
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.zeros(H.shape)
    D[..., 0, 0] = 1.0
    D[..., 1, 1] = 1.0
    D[..., 2, 2] = np.where(d == 0, 1.0, d)
    return U @ D @ Vt


def rotation_aligning(vector_from: np.ndarray, vector_to: np.ndarray) -> np.ndarray:
    """Smallest rotation taking the direction of ``vector_from`` to that of ``vector_to``: (..., 3) -> (..., 3, 3)."""
    a = _as_float64(vector_from)
    b = _as_float64(vector_to)
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    axis = np.cross(a, b)
    s = np.linalg.norm(axis, axis=-1)
    c = np.clip(np.sum(a * b, axis=-1), -1.0, 1.0)
    angle = np.arctan2(s, c)
    # Antiparallel vectors: any axis orthogonal to a works; take the one from the smallest component.
    anti = (s < 1e-12) & (c < 0)
    if np.any(anti):
        helper = np.eye(3)[np.argmin(np.abs(a), axis=-1)]
        ortho = np.cross(a, helper)
        axis = np.where(anti[..., None], ortho, axis)
        s = np.where(anti, np.linalg.norm(ortho, axis=-1), s)
    unit = axis / np.where(s < 1e-12, 1.0, s)[..., None]
    return axis_angle_to_matrix(unit * angle[..., None])


def random_rotations(n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` rotations drawn uniformly from SO(3) (normalised Gaussian quaternions): (n, 3, 3)."""
    q = rng.normal(size=(n, 4))
    return quaternion_xyzw_to_matrix(q)


def is_rotation_matrix(rotation: np.ndarray, atol: float = 1e-6) -> bool:
    """True when every matrix in (..., 3, 3) is orthonormal with det = +1 within ``atol``."""
    R = _as_float64(rotation)
    eye = np.broadcast_to(np.eye(3), R.shape)
    orthonormal = np.allclose(np.swapaxes(R, -1, -2) @ R, eye, atol=atol)
    return bool(orthonormal and np.allclose(np.linalg.det(R), 1.0, atol=atol))


def geodesic_angle_deg(rotation_a: np.ndarray, rotation_b: np.ndarray) -> np.ndarray:
    """Angle of ``R_a^T R_b`` in degrees, in [0, 180]; shapes (..., 3, 3) -> (...)."""
    Ra = _as_float64(rotation_a)
    Rb = _as_float64(rotation_b)
    rel = np.swapaxes(Ra, -1, -2) @ Rb
    # atan2 of (|skew part|, trace part) is accurate near 0 and 180 degrees, unlike acos.
    skew = np.stack([rel[..., 2, 1] - rel[..., 1, 2], rel[..., 0, 2] - rel[..., 2, 0],
                     rel[..., 1, 0] - rel[..., 0, 1]], axis=-1)
    sin2 = np.linalg.norm(skew, axis=-1)
    cos2 = np.trace(rel, axis1=-2, axis2=-1) - 1.0
    return np.degrees(np.arctan2(sin2, cos2))


def y_axis_angle_deg(rotation_a: np.ndarray, rotation_b: np.ndarray) -> np.ndarray:
    """Angle in degrees between the object Y axes (second columns) of two rotations: (..., 3, 3) -> (...)."""
    ya = _as_float64(rotation_a)[..., :, 1]
    yb = _as_float64(rotation_b)[..., :, 1]
    cross = np.linalg.norm(np.cross(ya, yb), axis=-1)
    dot = np.sum(ya * yb, axis=-1)
    return np.degrees(np.arctan2(cross, dot))


def rotation_error_deg(rotation_pred: np.ndarray, rotation_gt: np.ndarray, symmetric: bool | np.ndarray) -> np.ndarray:
    """Rotation error in degrees: geodesic angle, or the Y-axis angle for objects symmetric about Y."""
    sym = np.asarray(symmetric, dtype=bool)
    return np.where(sym, y_axis_angle_deg(rotation_pred, rotation_gt), geodesic_angle_deg(rotation_pred, rotation_gt))


def yaw_pitch_roll_deg(rotation: np.ndarray) -> np.ndarray:
    """Z-Y-X (yaw about Z, pitch about Y, roll about X) angles in degrees, for display: (..., 3, 3) -> (..., 3).

    ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``.
    """
    R = _as_float64(rotation)
    yaw = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    pitch = np.arctan2(-R[..., 2, 0], np.hypot(R[..., 2, 1], R[..., 2, 2]))
    roll = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    return np.degrees(np.stack([yaw, pitch, roll], axis=-1))


def euler_zyx_deg_to_matrix(yaw_pitch_roll: np.ndarray) -> np.ndarray:
    """Inverse of :func:`yaw_pitch_roll_deg`: (..., 3) degrees -> (..., 3, 3)."""
    yaw, pitch, roll = np.moveaxis(np.radians(_as_float64(yaw_pitch_roll)), -1, 0)
    z = np.zeros_like(yaw)
    o = np.ones_like(yaw)

    def mat(rows: list[list[np.ndarray]]) -> np.ndarray:
        return np.stack([np.stack(r, -1) for r in rows], -2)

    Rz = mat([[np.cos(yaw), -np.sin(yaw), z], [np.sin(yaw), np.cos(yaw), z], [z, z, o]])
    Ry = mat([[np.cos(pitch), z, np.sin(pitch)], [z, o, z], [-np.sin(pitch), z, np.cos(pitch)]])
    Rx = mat([[o, z, z], [z, np.cos(roll), -np.sin(roll)], [z, np.sin(roll), np.cos(roll)]])
    return Rz @ Ry @ Rx
