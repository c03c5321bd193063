"""Geometry in the conventions of docs/conventions.md: rotations, cameras, rigid transforms, boxes."""

from fsnet.shared.geometry.boxes import bbox_pixel_slices, bbox_xyxy_from_mask, box_corners_cam, box_corners_obj
from fsnet.shared.geometry.camera import (
    backproject_pixels,
    depth_to_points,
    intrinsics_matrix,
    pixel_grid,
    project_points,
)
from fsnet.shared.geometry.rotations import (
    axis_angle_to_matrix,
    euler_zyx_deg_to_matrix,
    geodesic_angle_deg,
    is_rotation_matrix,
    matrix_to_axis_angle,
    matrix_to_quaternion_xyzw,
    matrix_to_rotation_6d,
    quaternion_xyzw_to_matrix,
    random_rotations,
    rotation_6d_to_matrix,
    rotation_aligning,
    rotation_error_deg,
    rotation_from_vectors,
    y_axis_angle_deg,
    yaw_pitch_roll_deg,
)
from fsnet.shared.geometry.transforms import invert_transform, make_transform, transform_points

__all__ = [
    "axis_angle_to_matrix", "backproject_pixels", "bbox_pixel_slices", "bbox_xyxy_from_mask",
    "box_corners_cam", "box_corners_obj", "depth_to_points", "euler_zyx_deg_to_matrix",
    "geodesic_angle_deg", "intrinsics_matrix", "invert_transform", "is_rotation_matrix",
    "make_transform", "matrix_to_axis_angle", "matrix_to_quaternion_xyzw", "matrix_to_rotation_6d",
    "pixel_grid", "project_points", "quaternion_xyzw_to_matrix", "random_rotations",
    "rotation_6d_to_matrix", "rotation_aligning", "rotation_error_deg", "rotation_from_vectors",
    "transform_points", "y_axis_angle_deg", "yaw_pitch_roll_deg",
]
