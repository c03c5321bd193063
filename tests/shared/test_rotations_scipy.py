"""Every NumPy rotation conversion of shared/geometry/rotations.py against scipy.spatial.transform.Rotation.

scipy is the independent reference (its quaternions are x, y, z, w as ours; ``canonical=True`` is our
w >= 0 representative). Random inputs in batches of several leading dimensions, then the edge cases:
the identity, half turns (w = 0: the quaternion's and the axis's sign are not unique), angles just
below a half turn and just above zero, gimbal lock of the Euler angles, and float32-rounded matrices.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from fsnet.shared.geometry import (
    axis_angle_to_matrix,
    euler_zyx_deg_to_matrix,
    geodesic_angle_deg,
    is_rotation_matrix,
    matrix_to_axis_angle,
    matrix_to_quaternion_xyzw,
    quaternion_xyzw_to_matrix,
    random_rotations,
    rotation_aligning,
    rotation_from_vectors,
    yaw_pitch_roll_deg,
)
from tests.common import assert_close


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def edge_rotvecs(rng: np.random.Generator) -> np.ndarray:
    """(N, 3) axis-angle vectors at the edges: zero, tiny, half and nearly half turns, about the axes and others."""
    axes = np.concatenate([np.eye(3), -np.eye(3), unit(np.ones(3))[None], unit(rng.normal(size=(20, 3)))])
    angles = [0.0, 1e-12, 1e-8, 1e-4, np.pi - 1e-6, np.pi - 1e-9, np.pi]
    return np.concatenate([axes * a for a in angles])


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(2024)


def test_quaternion_to_matrix_matches_scipy(rng):
    q = rng.normal(size=(4, 50, 4)) * rng.uniform(1e-3, 1e3, size=(4, 50, 1))  # any non-zero norm
    ours = quaternion_xyzw_to_matrix(q)
    assert ours.shape == (4, 50, 3, 3)
    assert_close(ours, Rotation.from_quat(q.reshape(-1, 4)).as_matrix().reshape(4, 50, 3, 3), atol=1e-14)
    edges = Rotation.from_rotvec(edge_rotvecs(rng)).as_quat()
    assert_close(quaternion_xyzw_to_matrix(edges), Rotation.from_quat(edges).as_matrix(), atol=1e-14)
    assert_close(quaternion_xyzw_to_matrix([0.0, 0.0, 0.0, 2.0]), np.eye(3), atol=0)


def test_matrix_to_quaternion_matches_scipy(rng):
    R = random_rotations(600, rng).reshape(3, 200, 3, 3)
    ours = matrix_to_quaternion_xyzw(R)
    assert ours.shape == (3, 200, 4)
    assert_close(ours, Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat(canonical=True).reshape(3, 200, 4),
                 atol=1e-14)
    assert_close(matrix_to_quaternion_xyzw(np.eye(3)), [0.0, 0.0, 0.0, 1.0], atol=0)


def test_matrix_to_quaternion_at_the_edges_matches_scipy_up_to_the_sign_of_a_half_turn(rng):
    R = Rotation.from_rotvec(edge_rotvecs(rng)).as_matrix()
    ours, ref = matrix_to_quaternion_xyzw(R), Rotation.from_matrix(R).as_quat(canonical=True)
    assert np.all(ours[:, 3] >= 0)
    # At w = 0, q and -q both have w >= 0; scipy then makes the first non-zero component positive.
    sign = np.where(np.sum(ours * ref, axis=-1) < 0, -1.0, 1.0)
    assert np.all((sign > 0) | (np.abs(ref[:, 3]) < 1e-12))
    assert_close(ours * sign[:, None], ref, atol=1e-12)


def test_matrix_to_quaternion_of_float32_rounded_matrices_matches_scipy(rng):
    # What the network and the messages carry: rotations off orthonormal by float32 rounding.
    R = random_rotations(300, rng).astype(np.float32).astype(np.float64)
    assert_close(matrix_to_quaternion_xyzw(R), Rotation.from_matrix(R).as_quat(canonical=True), atol=1e-7)


def test_axis_angle_to_matrix_matches_scipy(rng):
    v = rng.normal(size=(5, 40, 3)) * 2.0  # angles well beyond pi too
    assert_close(axis_angle_to_matrix(v), Rotation.from_rotvec(v.reshape(-1, 3)).as_matrix().reshape(5, 40, 3, 3),
                 atol=1e-14)
    edges = edge_rotvecs(rng)
    assert_close(axis_angle_to_matrix(edges), Rotation.from_rotvec(edges).as_matrix(), atol=1e-15)
    assert_close(axis_angle_to_matrix(np.zeros(3)), np.eye(3), atol=0)


def test_matrix_to_axis_angle_matches_scipy(rng):
    R = random_rotations(400, rng)
    assert_close(matrix_to_axis_angle(R), Rotation.from_matrix(R).as_rotvec(), atol=1e-13)
    edges = edge_rotvecs(rng)
    R = Rotation.from_rotvec(edges).as_matrix()
    ours, ref = matrix_to_axis_angle(R), Rotation.from_matrix(R).as_rotvec()
    # A half turn about n is one about -n: the sign of the axis is not unique there.
    half = np.linalg.norm(ref, axis=-1) > np.pi - 1e-6
    sign = np.where(half & (np.sum(ours * ref, axis=-1) < 0), -1.0, 1.0)
    assert_close(ours * sign[:, None], ref, atol=1e-9)  # the axis of a near half turn is known to ~1e-9
    assert_close(np.linalg.norm(ours, axis=-1), np.linalg.norm(edges, axis=-1), atol=1e-9)


def test_euler_zyx_matches_scipy_intrinsic_zyx(rng):
    ypr = np.stack([rng.uniform(-180, 180, 300), rng.uniform(-90, 90, 300), rng.uniform(-180, 180, 300)], -1)
    ypr = np.concatenate([ypr, [[0.0, 0.0, 0.0], [30.0, 90.0, 10.0], [-45.0, -90.0, 120.0], [180.0, 0.0, -180.0]]])
    R = euler_zyx_deg_to_matrix(ypr)
    assert_close(R, Rotation.from_euler("ZYX", ypr, degrees=True).as_matrix(), atol=1e-14)
    # Away from gimbal lock the angles are unique (modulo a full turn: 180 is -180); at it, only the matrix is.
    away = np.abs(ypr[:, 1]) < 89.0
    turns = yaw_pitch_roll_deg(R[away]) - Rotation.from_matrix(R[away]).as_euler("ZYX", degrees=True)
    assert_close((turns + 180.0) % 360.0 - 180.0, np.zeros_like(turns), atol=1e-9)
    assert_close(euler_zyx_deg_to_matrix(yaw_pitch_roll_deg(R)), R, atol=1e-7)


def test_geodesic_angle_matches_scipy_magnitude(rng):
    Ra, Rb = random_rotations(300, rng), random_rotations(300, rng)
    spins = Rotation.from_rotvec(edge_rotvecs(rng)).as_matrix()
    Ra, Rb = np.concatenate([Ra, Ra[: len(spins)]]), np.concatenate([Rb, Ra[: len(spins)] @ spins])
    ref = np.degrees((Rotation.from_matrix(Ra).inv() * Rotation.from_matrix(Rb)).magnitude())
    assert_close(geodesic_angle_deg(Ra, Rb), ref, atol=1e-9)


def test_procrustes_matches_scipy_align_vectors(rng):
    for k in (2, 3, 7):
        a = rng.normal(size=(k, 3))
        b = a @ random_rotations(1, rng)[0].T + 0.1 * rng.normal(size=(k, 3))
        w = rng.uniform(0.1, 2.0, size=k)
        ref, _ = Rotation.align_vectors(b, a, weights=w)  # scipy: b ~ R a
        assert_close(rotation_from_vectors(a, b, w), ref.as_matrix(), atol=1e-12, what=f"{k} vectors")


def test_rotation_aligning_matches_scipy_single_vector_alignment(rng):
    a, b = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    b[0] = 3.0 * a[0]  # parallel: the identity
    for i in range(50):
        ref, _ = Rotation.align_vectors(b[i][None], a[i][None])  # the smallest rotation taking a to b
        assert_close(rotation_aligning(a[i], b[i]), ref.as_matrix(), atol=1e-12, what=f"pair {i}")
    # Antiparallel: the axis is a free choice; both give a half turn taking a to -a.
    R = rotation_aligning(a[1], -a[1])
    assert_close(R @ unit(a[1]), -unit(a[1]), atol=1e-12)
    assert np.degrees(Rotation.from_matrix(R).magnitude()) == pytest.approx(180.0, abs=1e-9)


def test_is_rotation_matrix_uses_its_tolerance_on_every_entry(rng):
    R = random_rotations(10, rng)
    assert is_rotation_matrix(R, atol=1e-12)
    stretched = R.copy()
    stretched[3, :, 0] *= 1 + 1e-7  # a column 1e-7 too long: R^T R - I is 2e-7 on the diagonal
    assert is_rotation_matrix(stretched, atol=1e-6) and not is_rotation_matrix(stretched, atol=1e-8)
    assert not is_rotation_matrix(np.diag([1.0, 1.0, -1.0]))  # orthonormal, but a reflection
    assert not is_rotation_matrix(np.full((3, 3), np.nan))
