"""Rotation conversions and rotation recovery in torch (batched, differentiable, any device).

CONVENTIONS (those of docs/conventions.md and shared/geometry/rotations.py, which these mirror)
- Column vectors: ``p_cam = R @ p_obj``; the columns of ``R`` (``(..., 3, 3)``) are the object's X, Y,
  Z axes in the camera frame. Rotations are proper (orthonormal, det = +1).
- Quaternions are ``(..., 4)`` in x, y, z, w order; encoders return the representative with w >= 0.
- Axis-angle vectors are ``axis * angle``, ``(..., 3)``, radians, angle in [0, pi].
- Euler angles are ``(..., 3)`` (yaw, pitch, roll) in radians with ``R = Rz(yaw) Ry(pitch) Rx(roll)``.
- The 6D representation is ``(R[:, 0], R[:, 1])``, ``(..., 6)``.
- The symmetric reference pose ``SYMMETRIC_REFERENCE = diag(1, -1, -1)`` is an object standing
  upright in front of the camera (object +Y = camera -y, "up" in the image; object +Z toward the
  camera). An object symmetric about its Y axis is given the rotation closest to it that has the
  right Y axis (:func:`symmetric_canonical_rotation`).
"""

from __future__ import annotations

import torch

_EPS = 1e-12

#: (3, 3) the rotation of an upright object facing the camera; see the CONVENTIONS block.
SYMMETRIC_REFERENCE = ((1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, -1.0))


def _eye_like(x: torch.Tensor, batch: tuple[int, ...]) -> torch.Tensor:
    return torch.eye(3, dtype=x.dtype, device=x.device).expand(*batch, 3, 3)


def skew(v: torch.Tensor) -> torch.Tensor:
    """Cross-product matrices: (..., 3) -> (..., 3, 3) with ``skew(a) @ b == cross(a, b)``."""
    x, y, z = v.unbind(-1)
    zero = torch.zeros_like(x)
    return torch.stack([torch.stack([zero, -z, y], -1), torch.stack([z, zero, -x], -1),
                        torch.stack([-y, x, zero], -1)], -2)


def quaternion_xyzw_to_matrix(quaternion_xyzw: torch.Tensor) -> torch.Tensor:
    """(..., 4) quaternions of any non-zero norm -> (..., 3, 3) rotations."""
    q = quaternion_xyzw / quaternion_xyzw.norm(dim=-1, keepdim=True).clamp_min(_EPS)
    x, y, z, w = q.unbind(-1)
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    return torch.stack([torch.stack(r, -1) for r in rows], -2)


def matrix_to_quaternion_xyzw(rotation: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotations -> (..., 4) unit quaternions with w >= 0 (largest-component branch, stable)."""
    m = rotation
    trace = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    # Four candidate (unnormalised) quaternions, each accurate when its own component is the largest.
    cand_w = torch.stack([m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1],
                          1 + trace], -1)
    cand_x = torch.stack([1 + 2 * m[..., 0, 0] - trace, m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0],
                          m[..., 2, 1] - m[..., 1, 2]], -1)
    cand_y = torch.stack([m[..., 0, 1] + m[..., 1, 0], 1 + 2 * m[..., 1, 1] - trace, m[..., 1, 2] + m[..., 2, 1],
                          m[..., 0, 2] - m[..., 2, 0]], -1)
    cand_z = torch.stack([m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1], 1 + 2 * m[..., 2, 2] - trace,
                          m[..., 1, 0] - m[..., 0, 1]], -1)
    cands = torch.stack([cand_w, cand_x, cand_y, cand_z], -2)  # (..., 4, 4)
    diag = torch.stack([1 + trace, cand_x[..., 0], cand_y[..., 1], cand_z[..., 2]], -1)
    best = diag.argmax(-1)
    q = cands.gather(-2, best[..., None, None].expand(*best.shape, 1, 4)).squeeze(-2)
    q = q / q.norm(dim=-1, keepdim=True).clamp_min(_EPS)
    return torch.where(q[..., 3:] < 0, -q, q)


def axis_angle_to_matrix(axis_angle: torch.Tensor) -> torch.Tensor:
    """Rodrigues' formula: (..., 3) axis * angle (radians) -> (..., 3, 3); smooth through angle 0."""
    angle2 = (axis_angle * axis_angle).sum(-1)[..., None, None]
    angle = angle2.clamp_min(_EPS).sqrt()
    small = angle2 < 1e-8
    # sin(a)/a and (1 - cos a)/a^2 with their Taylor series near zero (keeps gradients finite there).
    a = torch.where(small, 1 - angle2 / 6, torch.sin(angle) / angle)
    b = torch.where(small, 0.5 - angle2 / 24, (1 - torch.cos(angle)) / angle2.clamp_min(_EPS))
    K = skew(axis_angle)
    return _eye_like(axis_angle, axis_angle.shape[:-1]) + a * K + b * (K @ K)


def matrix_to_axis_angle(rotation: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (..., 3) axis * angle with the angle in [0, pi]."""
    q = matrix_to_quaternion_xyzw(rotation)
    xyz, w = q[..., :3], q[..., 3]
    s = xyz.norm(dim=-1)
    angle = 2 * torch.atan2(s, w)
    # angle / sin(angle / 2) -> 2 as the angle -> 0.
    scale = torch.where(s < 1e-12, torch.full_like(s, 2.0), angle / s.clamp_min(1e-12))
    return xyz * scale[..., None]


def euler_zyx_to_matrix(yaw_pitch_roll: torch.Tensor) -> torch.Tensor:
    """(..., 3) (yaw, pitch, roll) radians -> (..., 3, 3) = Rz(yaw) @ Ry(pitch) @ Rx(roll)."""
    yaw, pitch, roll = yaw_pitch_roll.unbind(-1)
    cy, sy, cp, sp, cr, sr = yaw.cos(), yaw.sin(), pitch.cos(), pitch.sin(), roll.cos(), roll.sin()
    rows = [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
    return torch.stack([torch.stack(r, -1) for r in rows], -2)


def matrix_to_euler_zyx(rotation: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (..., 3) (yaw, pitch, roll) radians, pitch in [-pi/2, pi/2]."""
    R = rotation
    yaw = torch.atan2(R[..., 1, 0], R[..., 0, 0])
    pitch = torch.atan2(-R[..., 2, 0], torch.hypot(R[..., 2, 1], R[..., 2, 2]))
    roll = torch.atan2(R[..., 2, 1], R[..., 2, 2])
    return torch.stack([yaw, pitch, roll], -1)


def matrix_to_rotation_6d(rotation: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (..., 6): the first two columns concatenated."""
    return torch.cat([rotation[..., :, 0], rotation[..., :, 1]], -1)


def procrustes_rotation(vectors_obj: torch.Tensor, vectors_cam: torch.Tensor,
                        weights: torch.Tensor | None = None) -> torch.Tensor:
    """Orthogonal Procrustes (Kabsch without translation) by SVD.

    ``argmin_R sum_k w_k |R a_k - b_k|^2`` over proper rotations. The observed vectors need not be
    orthogonal or of any particular length. Gradients flow through ``torch.linalg.svd`` and are
    finite where the singular values of ``sum_k w_k b_k a_k^T`` are distinct; nothing in this
    package differentiates through it (the losses are on the raw representations).

    Args:
        vectors_obj: (..., K, 3) canonical vectors in the object frame, K >= 2 and not all parallel.
        vectors_cam: (..., K, 3) their observations in the camera frame.
        weights: optional (..., K) non-negative weights.
    Returns:
        (..., 3, 3) proper rotations R_cam_from_obj.
    """
    a, b = vectors_obj, vectors_cam
    if weights is not None:
        b = b * weights[..., None]
    H = b.transpose(-1, -2) @ a  # sum_k w b_k a_k^T
    U, _, Vh = torch.linalg.svd(H)
    d = torch.linalg.det(U @ Vh)
    ones = torch.ones_like(d)
    D = torch.diag_embed(torch.stack([ones, ones, torch.where(d < 0, -ones, ones)], -1))
    return U @ D @ Vh


def nearest_rotation(matrix: torch.Tensor) -> torch.Tensor:
    """The rotation closest in Frobenius norm to any (..., 3, 3) matrix (special orthogonalisation)."""
    eye = _eye_like(matrix, matrix.shape[:-2])
    return procrustes_rotation(eye, matrix.transpose(-1, -2))


def rotation_aligning(vector_from: torch.Tensor, vector_to: torch.Tensor) -> torch.Tensor:
    """Smallest rotation turning the direction of ``vector_from`` into that of ``vector_to``.

    Args:
        vector_from, vector_to: (..., 3), any non-zero length.
    Returns:
        (..., 3, 3). For opposite directions (undefined axis) it turns by pi about an axis orthogonal
        to ``vector_from``.
    """
    a = vector_from / vector_from.norm(dim=-1, keepdim=True).clamp_min(_EPS)
    b = vector_to / vector_to.norm(dim=-1, keepdim=True).clamp_min(_EPS)
    axis = torch.linalg.cross(a, b)
    s = axis.norm(dim=-1)
    c = (a * b).sum(-1).clamp(-1.0, 1.0)
    angle = torch.atan2(s, c)
    helper = torch.eye(3, dtype=a.dtype, device=a.device)[a.abs().argmin(-1)]
    ortho = torch.linalg.cross(a, helper)
    anti = (s < 1e-9) & (c < 0)
    axis = torch.where(anti[..., None], ortho, axis)
    unit = axis / axis.norm(dim=-1, keepdim=True).clamp_min(_EPS)
    return axis_angle_to_matrix(unit * angle[..., None])


def symmetric_reference(like: torch.Tensor) -> torch.Tensor:
    """``SYMMETRIC_REFERENCE`` as a (3, 3) tensor with the dtype and device of ``like``."""
    return torch.tensor(SYMMETRIC_REFERENCE, dtype=like.dtype, device=like.device)


def rotation_from_y_axis(y_axis_cam: torch.Tensor) -> torch.Tensor:
    """The rotation closest to ``SYMMETRIC_REFERENCE`` whose object Y axis points along ``y_axis_cam``.

    Args:
        y_axis_cam: (..., 3) any non-zero length, camera frame.
    Returns:
        (..., 3, 3) proper rotations; undefined (but finite) only for a Y axis pointing straight down
        in the image (camera +y), the one direction opposite to the reference.
    """
    ref = symmetric_reference(y_axis_cam)
    return rotation_aligning(ref[:, 1].expand_as(y_axis_cam), y_axis_cam) @ ref


def symmetric_canonical_rotation(rotation: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (..., 3, 3): the representative of ``R``'s class under rotations about object Y.

    Every rotation with the same Y axis maps to the same matrix, so a regression target built from
    it is well defined for objects symmetric about Y.
    """
    return rotation_from_y_axis(rotation[..., :, 1])
