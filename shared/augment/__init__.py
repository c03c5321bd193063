"""Online augmentation of collated batches in torch, on the training device.

See docs/data-pipeline.md for the equations and shared/augment/pipeline.py for the order.
"""

from fsnet.shared.augment.cage import (
    CageDeformation,
    DeformConfig,
    apply_cage_deformation,
    sample_cage_deformations,
)
from fsnet.shared.augment.cage_rules import DEFAULT_CAGE_RULES, CageRule, CageRuleTables, rule_tables
from fsnet.shared.augment.frames import points_cam_to_obj, points_obj_to_cam
from fsnet.shared.augment.pipeline import REQUIRED_KEYS, AugmentConfig, BatchAugmenter
from fsnet.shared.augment.point_jitter import PointJitterConfig, jitter_points
from fsnet.shared.augment.rigid import (
    RigidPerturbConfig,
    apply_rigid_perturbation,
    axis_angle_to_matrix,
    sample_rigid_perturbations,
)

__all__ = [
    "DEFAULT_CAGE_RULES", "REQUIRED_KEYS", "AugmentConfig", "BatchAugmenter", "CageDeformation", "CageRule",
    "CageRuleTables", "DeformConfig", "PointJitterConfig", "RigidPerturbConfig", "apply_cage_deformation",
    "apply_rigid_perturbation", "axis_angle_to_matrix", "jitter_points", "points_cam_to_obj",
    "points_obj_to_cam", "rule_tables", "sample_cage_deformations", "sample_rigid_perturbations",
]
