"""Geometry conventions as float64 properties (tolerances stated per test)."""

from __future__ import annotations

import numpy as np
import pytest

from fsnet.shared.geometry import (
    axis_angle_to_matrix,
    backproject_pixels,
    bbox_pixel_slices,
    bbox_xyxy_from_mask,
    box_corners_cam,
    box_corners_obj,
    depth_to_points,
    euler_zyx_deg_to_matrix,
    geodesic_angle_deg,
    intrinsics_matrix,
    invert_transform,
    is_rotation_matrix,
    make_transform,
    matrix_to_axis_angle,
    matrix_to_quaternion_xyzw,
    matrix_to_rotation_6d,
    project_points,
    quaternion_xyzw_to_matrix,
    random_rotations,
    rotation_6d_to_matrix,
    rotation_aligning,
    rotation_error_deg,
    rotation_from_vectors,
    transform_points,
    y_axis_angle_deg,
    yaw_pitch_roll_deg,
)
from tests.common import assert_close

K_REAL275 = intrinsics_matrix(591.0125, 590.16775, 322.525, 244.11084)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(1234)


def test_random_rotations_are_proper(rng):
    R = random_rotations(500, rng)
    assert R.shape == (500, 3, 3)
    assert is_rotation_matrix(R, atol=1e-12)


def test_quaternion_round_trip_up_to_sign(rng):
    q = rng.normal(size=(500, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    q2 = matrix_to_quaternion_xyzw(quaternion_xyzw_to_matrix(q))
    # q and -q are the same rotation; the encoder picks w >= 0.
    assert np.all(q2[:, 3] >= 0)
    assert_close(q2, q * np.sign(q[:, 3:4]), atol=1e-12)


def test_quaternion_order_is_xyzw():
    # 90 degrees about +Z: x -> y. In x, y, z, w order the quaternion is (0, 0, sin45, cos45).
    s = np.sqrt(0.5)
    R = quaternion_xyzw_to_matrix(np.array([0.0, 0.0, s, s]))
    assert_close(R @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)
    assert_close(matrix_to_quaternion_xyzw(R), [0.0, 0.0, s, s], atol=1e-15)


def test_quaternion_zero_norm_rejected():
    with pytest.raises(ValueError, match="zero norm"):
        quaternion_xyzw_to_matrix(np.zeros(4))


def test_matrix_to_quaternion_near_180_degrees(rng):
    # The trace branch is unstable near 180 degrees; the largest-diagonal branch is not.
    axes = rng.normal(size=(50, 3))
    axes /= np.linalg.norm(axes, axis=-1, keepdims=True)
    R = axis_angle_to_matrix(axes * (np.pi - 1e-9))
    assert_close(quaternion_xyzw_to_matrix(matrix_to_quaternion_xyzw(R)), R, atol=1e-9)


def test_axis_angle_round_trip(rng):
    axes = rng.normal(size=(300, 3))
    axes /= np.linalg.norm(axes, axis=-1, keepdims=True)
    angles = rng.uniform(0, np.pi - 1e-3, size=(300, 1))
    v = axes * angles
    assert_close(matrix_to_axis_angle(axis_angle_to_matrix(v)), v, atol=1e-10)
    assert_close(axis_angle_to_matrix(np.zeros(3)), np.eye(3), atol=0)
    assert_close(axis_angle_to_matrix(np.array([1e-10, 0, 0])), np.eye(3), atol=1e-9)


def test_axis_angle_agrees_with_quaternion(rng):
    v = rng.normal(size=(100, 3))
    angle = np.linalg.norm(v, axis=-1, keepdims=True)
    q = np.concatenate([v / angle * np.sin(angle / 2), np.cos(angle / 2)], axis=-1)
    assert_close(axis_angle_to_matrix(v), quaternion_xyzw_to_matrix(q), atol=1e-12)


def test_rotation_6d_round_trip_and_gram_schmidt(rng):
    R = random_rotations(200, rng)
    assert_close(rotation_6d_to_matrix(matrix_to_rotation_6d(R)), R, atol=1e-12)
    noisy = rotation_6d_to_matrix(matrix_to_rotation_6d(R) + 0.05 * rng.normal(size=(200, 6)))
    assert is_rotation_matrix(noisy, atol=1e-12)


def test_geodesic_angle_known_values(rng):
    R = random_rotations(20, rng)
    assert_close(geodesic_angle_deg(R, R), np.zeros(20), atol=1e-6)
    for deg in (1e-4, 1.0, 37.0, 90.0, 179.999):
        Rz = axis_angle_to_matrix(np.array([0.0, 0.0, np.radians(deg)]))
        assert_close(geodesic_angle_deg(R, R @ Rz), np.full(20, deg), atol=1e-7, what=f"{deg} deg")


def test_symmetric_error_ignores_rotation_about_y(rng):
    R = random_rotations(50, rng)
    spin = axis_angle_to_matrix(np.array([0.0, 1.3, 0.0]))  # about the object's own Y axis
    assert_close(rotation_error_deg(R @ spin, R, symmetric=True), np.zeros(50), atol=1e-6)
    assert_close(rotation_error_deg(R @ spin, R, symmetric=False), np.full(50, np.degrees(1.3)), atol=1e-7)
    tilt = axis_angle_to_matrix(np.array([np.radians(10.0), 0.0, 0.0]))  # tilts Y by 10 degrees
    assert_close(y_axis_angle_deg(R @ tilt @ spin, R), np.full(50, 10.0), atol=1e-7)


def test_procrustes_recovers_rotation_from_noisy_nonorthogonal_vectors(rng):
    R = random_rotations(100, rng)
    axes_obj = np.broadcast_to(np.eye(3)[[1, 0]], (100, 2, 3))  # green (Y) and red (X)
    observed = np.einsum("bij,bkj->bki", R, axes_obj)
    assert_close(rotation_from_vectors(axes_obj, observed), R, atol=1e-10)
    noisy = observed * rng.uniform(0.5, 2.0, size=(100, 2, 1)) + 0.02 * rng.normal(size=(100, 2, 3))
    R_hat = rotation_from_vectors(axes_obj, noisy)
    assert is_rotation_matrix(R_hat, atol=1e-10)
    assert np.all(geodesic_angle_deg(R_hat, R) < 5.0)


def test_procrustes_single_vector_aligns_it(rng):
    R = random_rotations(50, rng)
    y_obj = np.broadcast_to([[0.0, 1.0, 0.0]], (50, 1, 3))
    R_hat = rotation_from_vectors(y_obj, R[:, None, :, 1])
    assert is_rotation_matrix(R_hat, atol=1e-10)
    assert_close(y_axis_angle_deg(R_hat, R), np.zeros(50), atol=1e-5)


def test_rotation_aligning_antiparallel():
    R = rotation_aligning(np.array([0.0, 1.0, 0.0]), np.array([0.0, -1.0, 0.0]))
    assert is_rotation_matrix(R, atol=1e-12)
    assert_close(R @ [0.0, 1.0, 0.0], [0.0, -1.0, 0.0], atol=1e-12)


def test_euler_display_round_trip(rng):
    ypr = np.stack([rng.uniform(-179, 179, 100), rng.uniform(-89, 89, 100), rng.uniform(-179, 179, 100)], -1)
    R = euler_zyx_deg_to_matrix(ypr)
    assert is_rotation_matrix(R, atol=1e-12)
    assert_close(yaw_pitch_roll_deg(R), ypr, atol=1e-9)


def test_transform_inverse_and_composition(rng):
    R = random_rotations(10, rng)
    t = rng.normal(size=(10, 3))
    T = make_transform(R, t)
    assert_close(T @ invert_transform(T), np.broadcast_to(np.eye(4), T.shape), atol=1e-12)
    p = rng.normal(size=(20, 3))
    assert_close(transform_points(T[0], p), p @ R[0].T + t[0], atol=1e-12)
    assert_close(transform_points(T[0] @ T[1], p), transform_points(T[0], transform_points(T[1], p)), atol=1e-12)


def test_projection_backprojection_are_inverses(rng):
    uv = rng.uniform([-50, -50], [700, 500], size=(1000, 2))
    z = rng.uniform(0.1, 5.0, size=1000)
    p = backproject_pixels(uv, z, K_REAL275)
    assert_close(p[:, 2], z, atol=0)
    assert_close(project_points(p, K_REAL275), uv, atol=1e-9)
    q = rng.uniform([-1, -1, 0.2], [1, 1, 3], size=(1000, 3))
    assert_close(backproject_pixels(project_points(q, K_REAL275), q[:, 2], K_REAL275), q, atol=1e-12)


def test_pixel_centre_convention():
    # The principal point is the pixel centre where the optical axis hits the image.
    K = intrinsics_matrix(500.0, 500.0, 2.0, 3.0)
    assert_close(project_points(np.array([[0.0, 0.0, 1.0]]), K), [[2.0, 3.0]], atol=0)
    depth = np.zeros((5, 5))
    depth[3, 2] = 2.0  # row 3, column 2
    points, vu = depth_to_points(depth, K)
    assert_close(points, [[0.0, 0.0, 2.0]], atol=0)
    assert vu.tolist() == [[3, 2]]


def test_depth_is_z_not_ray_length(rng):
    # A fronto-parallel plane at z = 1 m has constant depth everywhere, including the corners.
    depth = np.ones((48, 64))
    points, _ = depth_to_points(depth, intrinsics_matrix(50.0, 50.0, 31.5, 23.5))
    assert_close(points[:, 2], np.ones(48 * 64), atol=0)
    assert np.linalg.norm(points, axis=-1).max() > 1.2


def test_depth_to_points_skips_invalid_and_masks():
    depth = np.array([[0.0, 1.0], [np.nan, 2.0]])
    mask = np.array([[True, False], [True, True]])
    points, vu = depth_to_points(depth, intrinsics_matrix(1.0, 1.0, 0.0, 0.0), mask=mask)
    assert vu.tolist() == [[1, 1]]
    assert_close(points, [[2.0, 2.0, 2.0]], atol=0)


def test_box_corner_order_and_pose(rng):
    size = np.array([0.1, 0.2, 0.3])
    c = box_corners_obj(size)
    assert_close(c[0], -size / 2, atol=0)
    assert_close(c[7], size / 2, atol=0)
    assert_close(c[1], [-0.05, -0.1, 0.15], atol=0)  # index 4*ix + 2*iy + iz
    assert_close(c[4], [0.05, -0.1, -0.15], atol=0)
    R, t = random_rotations(1, rng)[0], np.array([0.1, -0.2, 0.9])
    cam = box_corners_cam(R, t, size)
    assert_close(cam.mean(axis=0), t, atol=1e-12)  # origin = box centre
    assert_close(cam, c @ R.T + t, atol=1e-12)
    with pytest.raises(ValueError, match="size_m"):
        box_corners_obj(np.array([0.1, -0.2, 0.3]))


def test_bbox_from_mask_and_pixel_slices_agree(rng):
    mask = np.zeros((40, 50), dtype=bool)
    mask[5:17, 8:30] = True
    box = bbox_xyxy_from_mask(mask)
    assert box == (8.0, 5.0, 30.0, 17.0)  # width x2 - x1 = 22 pixels
    rows, cols = bbox_pixel_slices(box, 40, 50)
    assert (rows, cols) == (slice(5, 17), slice(8, 30))
    assert bbox_xyxy_from_mask(np.zeros((4, 4), dtype=bool)) is None
    assert bbox_pixel_slices((60.0, 0.0, 70.0, 10.0), 40, 50) is None
    assert bbox_pixel_slices((-10.0, -5.0, 5.0, 3.0), 40, 50) == (slice(0, 3), slice(0, 5))


def test_projected_box_of_a_fronto_parallel_square():
    # A square of side 0.2 m at z = 1 m centred on the axis spans 2 * fx * 0.1 pixels.
    K = intrinsics_matrix(500.0, 500.0, 319.5, 239.5)
    corners = box_corners_cam(np.eye(3), np.array([0.0, 0.0, 1.0]), np.array([0.2, 0.2, 0.0]))
    uv = project_points(corners, K)
    assert_close(uv.max(0) - uv.min(0), [100.0, 100.0], atol=1e-9)
