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

Every function is vectorised over the leading dimensions and agrees with
``scipy.spatial.transform.Rotation`` where it has a twin (tests/shared/test_rotations_scipy.py).
They stay NumPy rather than calling scipy: the matrix-to-quaternion and matrix-to-axis-angle
encoders are 2-4x faster than scipy's ``from_matrix`` (20 000 matrices, and one), the decoders
2-4x slower than scipy's (under 0.1 us a matrix in a batch), and importing ``scipy.spatial`` would
add half a second to every process that imports the messages, which convert one matrix at a time.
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
    norm2 = np.einsum("...i,...i->...", q, q)
    if np.any(norm2 < _EPS**2):
        raise ValueError("quaternion_xyzw has zero norm")
    x, y, z, w = np.moveaxis(q, -1, 0)
    s = 2.0 / norm2  # R = I + (2 / |q|^2) (...) holds for any non-zero q: no separate normalisation
    xs, ys, zs = x * s, y * s, z * s
    xx, xy, xz, yy, yz, zz = x * xs, x * ys, x * zs, y * ys, y * zs, z * zs
    wx, wy, wz = w * xs, w * ys, w * zs
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 0, 2] = 1.0 - (yy + zz), xy - wz, xz + wy
    R[..., 1, 0], R[..., 1, 1], R[..., 1, 2] = xy + wz, 1.0 - (xx + zz), yz - wx
    R[..., 2, 0], R[..., 2, 1], R[..., 2, 2] = xz - wy, yz + wx, 1.0 - (xx + yy)
    return R


def matrix_to_quaternion_xyzw(rotation: np.ndarray) -> np.ndarray:
    """Quaternions (x, y, z, w) with w >= 0 from rotation matrices (..., 3, 3) -> (..., 4).

    Row k of the symmetric matrix ``K`` below is ``4 q_k (x, y, z, w)``, and its diagonal is
    ``4 q_k^2``: the row of the largest diagonal entry divides by the largest component, which is
    stable for every angle (near 180 degrees, where w -> 0, too).
    """
    R = _as_float64(rotation)
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = np.moveaxis(R.reshape(R.shape[:-2] + (9,)), -1, 0)
    trace = m00 + m11 + m22
    K = np.empty(R.shape[:-2] + (4, 4))
    K[..., 0, 0], K[..., 1, 1] = 1.0 + 2.0 * m00 - trace, 1.0 + 2.0 * m11 - trace
    K[..., 2, 2], K[..., 3, 3] = 1.0 + 2.0 * m22 - trace, 1.0 + trace
    K[..., 0, 1] = K[..., 1, 0] = m01 + m10
    K[..., 0, 2] = K[..., 2, 0] = m02 + m20
    K[..., 1, 2] = K[..., 2, 1] = m12 + m21
    K[..., 0, 3] = K[..., 3, 0] = m21 - m12
    K[..., 1, 3] = K[..., 3, 1] = m02 - m20
    K[..., 2, 3] = K[..., 3, 2] = m10 - m01
    best = np.argmax(np.diagonal(K, axis1=-2, axis2=-1), axis=-1)
    q = np.take_along_axis(K, best[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., 3:] < 0, -q, q)


def axis_angle_to_matrix(axis_angle_rad: np.ndarray) -> np.ndarray:
    """Rodrigues' formula: axis-angle vectors (..., 3), angle = norm in radians -> (..., 3, 3).

    ``R = I + a K + b K^2`` with ``K`` the cross-product matrix of ``v``, ``a = sin(t) / t`` and
    ``b = (1 - cos t) / t^2 = (sin(t/2) / (t/2))^2 / 2``, both through ``np.sinc``, exact at t = 0.
    """
    v = _as_float64(axis_angle_rad)
    x, y, z = np.moveaxis(v, -1, 0)
    angle = np.sqrt(x * x + y * y + z * z)
    a = np.sinc(angle / np.pi)
    b = 0.5 * np.sinc(angle / (2.0 * np.pi)) ** 2
    ax, ay, az = a * x, a * y, a * z
    bxy, bxz, byz = b * x * y, b * x * z, b * y * z
    R = np.empty(v.shape[:-1] + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 0, 2] = 1.0 - b * (y * y + z * z), bxy - az, bxz + ay
    R[..., 1, 0], R[..., 1, 1], R[..., 1, 2] = bxy + az, 1.0 - b * (x * x + z * z), byz - ax
    R[..., 2, 0], R[..., 2, 1], R[..., 2, 2] = bxz - ay, byz + ax, 1.0 - b * (x * x + y * y)
    return R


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
    """True when every matrix in (..., 3, 3) is orthonormal with det = +1: every entry of ``R^T R - I``
    and ``det R - 1`` within ``atol`` (absolutely; NaN fails)."""
    R = _as_float64(rotation)
    with np.errstate(invalid="ignore"):  # NaN entries: not a rotation, without a warning
        gram_err = np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3))
        det_err = np.abs(np.linalg.det(R) - 1.0)
    return bool(np.all(gram_err <= atol) and np.all(det_err <= atol))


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
