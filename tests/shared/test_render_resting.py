"""Objects resting in their stable poses (shared/render/placement.py ``stable_rotations``, the sampler's
``stable_pose_probability``): each pose really is stable, scenes use them, labels stay exact, and the
default configuration draws the scenes it always drew."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import Delaunay

from fsnet.shared.categories import CATEGORIES
from fsnet.shared.render import FrameSeeds, SceneConfig, SceneSampler
from fsnet.shared.render.placement import stable_rotations
from fsnet.shared.shapes import ShapeSource, make_procedural_shape
from tests.shared.test_render_frames import check_placement

SUPPORT_TOLERANCE_M = 1e-4


def up_axis_world(rotation: np.ndarray) -> np.ndarray:
    return rotation[:, 1]  # the object's canonical +Y (its up axis upright), in the world


@pytest.mark.parametrize("category", CATEGORIES)
def test_every_stable_pose_rests_on_a_face_under_its_centre_of_mass(category):
    """Checked without trimesh: the centre of mass projects inside the polygon the lowest points span."""
    mesh = make_procedural_shape(category, 2).mesh
    rotations, probabilities = stable_rotations(mesh)
    assert len(rotations) >= 2 and probabilities.sum() == pytest.approx(1.0) and (probabilities > 0).all()
    vertices = np.asarray(mesh.vertices)
    for R in rotations[probabilities > 0.02]:
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-9) and np.linalg.det(R) == pytest.approx(1.0)
        world = vertices @ R.T
        support = world[world[:, 2] < world[:, 2].min() + SUPPORT_TOLERANCE_M][:, :2]
        centre = R @ mesh.center_mass
        assert Delaunay(support).find_simplex(centre[:2]) >= 0, f"{category}: tips over"


def test_scenes_with_stable_poses_lie_objects_down_on_the_table_without_overlap():
    shapes = ShapeSource(CATEGORIES, split="test", instances_per_category=5)
    config = SceneConfig(objects=(4, 5), stable_pose_probability=1.0)
    sampler = SceneSampler(config, CATEGORIES, shapes.pick)
    seeds = FrameSeeds(3)
    ups, lying = [], 0
    for s in range(10):
        scene = sampler.sample_scene(seeds.scene_rng(s))
        check_placement(scene, config)
        for obj in scene.objects:
            up = up_axis_world(obj.T_world_from_obj[:3, :3])
            ups.append(up[2])
            lying += obj.shape.category in ("bottle", "can") and abs(up[2]) < 0.2
    assert lying >= 3, "bottles and cans mostly lie on their side"
    assert min(ups) < -0.5 or sum(abs(u) < 0.2 for u in ups) > len(ups) // 3  # not all upright


def test_the_default_draws_the_scenes_it_always_drew():
    """stable_pose_probability = 0 consumes no random number: seeds keep their scenes."""
    shapes = ShapeSource(CATEGORIES, split="train", instances_per_category=5)
    default = SceneSampler(SceneConfig(), CATEGORIES, shapes.pick).sample_scene(FrameSeeds(7).scene_rng(0))
    explicit = SceneSampler(SceneConfig(stable_pose_probability=0.0), CATEGORIES, shapes.pick).sample_scene(
        FrameSeeds(7).scene_rng(0))
    for a, b in zip(default.objects, explicit.objects, strict=True):
        assert np.array_equal(a.T_world_from_obj, b.T_world_from_obj)
    assert all(up_axis_world(o.T_world_from_obj[:3, :3])[2] > np.cos(np.radians(21)) for o in default.objects)


def test_a_probability_outside_0_1_is_named():
    with pytest.raises(ValueError, match="stable_pose_probability"):
        SceneConfig(stable_pose_probability=1.5)
