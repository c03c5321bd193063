"""Objects placed against each other (shared/render/contact.py, the sampler's ``touching_probability``):
the polygon distance is right, touching objects are 0.5-1 mm apart and never interpenetrate, the default
draws the scenes it always drew, and a touching pair renders as two adjacent masks."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import binary_dilation
from scipy.spatial import ConvexHull, cKDTree

from fsnet.services.render.settings import RenderSettings, SceneSettings
from fsnet.shared.categories import CATEGORIES
from fsnet.shared.messages import REAL275_INTRINSICS
from fsnet.shared.render import FrameRenderer, FrameSeeds, PyrenderBackend, SceneConfig, SceneSampler
from fsnet.shared.render.contact import polygon_distance_m, polygons_intersect, touching_offset_m
from fsnet.shared.render.intrinsics import scaled_intrinsics
from fsnet.shared.render.placement import footprint_radius_m
from fsnet.shared.shapes import ShapeSource

SPACING_M = 2e-4  # boundary sampling of the reference
TOUCH_MAX_M = 3e-3


def square(centre=(0.0, 0.0), side=1.0, angle=0.0) -> np.ndarray:
    corners = 0.5 * side * np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    c, s = np.cos(angle), np.sin(angle)
    return corners @ np.array([[c, s], [-s, c]]) + np.asarray(centre)


def boundary_samples(polygon: np.ndarray, spacing: float) -> np.ndarray:
    """Points along every edge (its vertices included), at most ``spacing`` apart."""
    out = []
    for a, b in zip(polygon, np.roll(polygon, -1, axis=0), strict=True):
        n = max(int(np.ceil(np.linalg.norm(b - a) / spacing)), 1)
        out.append(a + np.linspace(0.0, 1.0, n, endpoint=False)[:, None] * (b - a))
    return np.concatenate(out)


def inside(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """(P,) whether each point lies in the polygon: on the inner side of all of qhull's facet planes."""
    planes = ConvexHull(polygon).equations  # (F, 3): unit outward normal, offset
    return (points @ planes[:, :2].T + planes[:, 2] <= 0.0).all(axis=1)


def reference_gap(a: np.ndarray, b: np.ndarray, spacing: float) -> float:
    """Brute force: -1 when one polygon has a boundary sample inside the other, else the smallest
    distance between boundary samples (at most about spacing / 2 above the true distance)."""
    pa, pb = boundary_samples(a, spacing), boundary_samples(b, spacing)
    if inside(pb, a).any() or inside(pa, b).any():
        return -1.0
    return float(cKDTree(pb).query(pa)[0].min())


@pytest.mark.parametrize("b, expected", [
    (square((2.0, 0.0)), 1.0),                              # side by side
    (square((2.0, 3.0)), np.hypot(1.0, 2.0)),               # corner to corner
    (square((0.5, 0.5)), 0.0),                              # overlapping
    (square((1.0, 0.0)), 0.0),                              # sharing an edge
    (square((0.1, 0.0), side=0.2), 0.0),                    # inside
    (square((2.0, 0.0), angle=np.pi / 4), 1.5 - np.sqrt(0.5)),  # a diamond's corner to an edge
    (square((2.0, 2.0), angle=np.pi / 4), 2 * np.sqrt(2) - np.sqrt(0.5) - 0.5),  # a corner to a diamond's edge
    (np.array([[1.5, -1.0], [3.0, 0.0], [1.5, 1.0]]), 1.0),  # a triangle's edge facing the square's
    (np.array([[1.0, 0.0], [3.0, -1.0], [3.0, 1.0]]), 0.5),  # a triangle's corner at the edge
])
def test_the_distance_of_a_unit_square_to_known_polygons(b, expected):
    a = square()
    assert polygon_distance_m(a, b) == pytest.approx(expected, abs=1e-12)
    assert polygon_distance_m(b, a) == pytest.approx(expected, abs=1e-12)
    assert polygons_intersect(a, b) == (expected == 0.0)


def test_the_distance_of_random_convex_polygons_agrees_with_dense_sampling():
    rng = np.random.default_rng(0)
    checked = {"apart": 0, "overlapping": 0}
    for _ in range(400):
        polygons = []
        for _ in range(2):
            points = rng.normal(0.0, rng.uniform(0.1, 0.4), (int(rng.integers(3, 12)), 2))
            polygons.append(points[ConvexHull(points).vertices] + rng.uniform(-0.8, 0.8, 2))
        a, b = polygons
        reference, distance = reference_gap(a, b, 2e-3), polygon_distance_m(a, b)
        if reference < 0:
            assert distance == 0.0 and polygons_intersect(a, b)
            checked["overlapping"] += 1
        elif reference > 4e-3:  # clear of the sampling's resolution
            assert reference - 2e-3 <= distance <= reference + 1e-12
            checked["apart"] += 1
    assert min(checked.values()) > 100, checked


@pytest.mark.parametrize("angle", np.linspace(0.0, 2 * np.pi, 13))
def test_sliding_a_polygon_against_another_leaves_the_contact_gap(angle):
    fixed, moving = square(side=0.1), square(side=0.06, angle=0.3) - 0.01
    direction = np.array([np.cos(angle), np.sin(angle)])
    offset = touching_offset_m(fixed, moving, direction, gap_m=5e-4, tolerance_m=5e-4)
    assert 5e-4 <= polygon_distance_m(fixed, moving + offset) <= 1e-3
    # It came from ``direction``: the offset lies on the ray through the two vertex means.
    along = offset - (fixed.mean(axis=0) - moving.mean(axis=0))
    assert along @ direction > 0 and abs(along @ np.array([-direction[1], direction[0]])) < 1e-12


def world_hull(obj) -> np.ndarray:
    """The object's mesh vertices in the world, projected on the table, their convex hull (scipy)."""
    T = obj.T_world_from_obj
    xy = (np.asarray(obj.shape.mesh.vertices) @ T[:3, :3].T + T[:3, 3])[:, :2]
    return xy[ConvexHull(xy).vertices]


def touching_scenes(count: int, objects=(4, 5), seed=11, **config):
    shapes = ShapeSource(CATEGORIES, split="test", instances_per_category=5)
    config = SceneConfig(objects=objects, touching_probability=1.0, **config)
    sampler = SceneSampler(config, CATEGORIES, shapes.pick)
    return config, [sampler.sample_scene(FrameSeeds(seed).scene_rng(s)) for s in range(count)]


def hull_gaps(hulls: list[np.ndarray], far_m: float) -> dict[tuple[int, int], float]:
    """``reference_gap`` of every pair i < j; pairs whose vertex means are too far apart for their
    vertices to come within ``far_m`` count as ``far_m`` (sampling them would be slow)."""
    gaps = {}
    for i in range(len(hulls)):
        for j in range(i + 1, len(hulls)):
            a, b = hulls[i], hulls[j]
            reach = [np.linalg.norm(h - h.mean(axis=0), axis=1).max() for h in (a, b)]
            if np.linalg.norm(a.mean(axis=0) - b.mean(axis=0)) - sum(reach) >= far_m:
                gaps[i, j] = far_m
            else:
                gaps[i, j] = reference_gap(a, b, SPACING_M)
    return gaps


def test_touching_objects_are_0_to_3_mm_apart_and_never_interpenetrate():
    config, scenes = touching_scenes(30)
    later, touching = 0, 0
    for scene in scenes:
        for obj in scene.objects:
            T = obj.T_world_from_obj
            world_z = np.asarray(obj.shape.mesh.vertices) @ T[2, :3] + T[2, 3]
            assert world_z.min() == pytest.approx(0.0, abs=1e-9), "resting on the table"
            radius = footprint_radius_m(obj.shape.size_m, T[:3, :3])
            assert np.hypot(T[0, 3], T[1, 3]) + radius <= config.placement_radius_m + 1e-9
        gaps = hull_gaps([world_hull(o) for o in scene.objects], config.footprint_gap_m)
        assert min(gaps.values()) >= 0.0, "no two footprints overlap"
        # A pair is either touching or as far apart as untouched objects always are.
        assert all(g <= TOUCH_MAX_M or g >= config.footprint_gap_m - 1e-9 for g in gaps.values()), gaps
        for j in range(1, len(scene.objects)):
            later += 1
            touching += min(gaps[i, j] for i in range(j)) <= TOUCH_MAX_M
    assert touching >= 0.6 * later, f"{touching} of {later} objects after the first touch an earlier one"


def test_touching_keeps_discs_clear_of_distractors():
    _, scenes = touching_scenes(8, distractors=(2, 2))
    for scene in scenes:
        objects = [(o.T_world_from_obj, o.shape.size_m) for o in scene.objects]
        for d in scene.distractors:
            size = d.mesh.bounds[1] - d.mesh.bounds[0]
            rd = footprint_radius_m(size, d.T_world_from_obj[:3, :3])
            for T, size_m in objects:
                gap = np.hypot(*(T[:2, 3] - d.T_world_from_obj[:2, 3])) - rd - footprint_radius_m(size_m, T[:3, :3])
                assert gap >= 0.01 - 1e-9


def test_probability_0_draws_the_scenes_it_always_drew():
    """touching_probability = 0 consumes no random number: seeds keep their scenes."""
    shapes = ShapeSource(CATEGORIES, split="train", instances_per_category=5)
    samplers = [SceneSampler(c, CATEGORIES, shapes.pick)
                for c in (SceneConfig(), SceneConfig(), SceneConfig(touching_probability=0.0))]
    for s in range(8):
        scenes = [sampler.sample_scene(FrameSeeds(7).scene_rng(s)) for sampler in samplers]
        for other in scenes[1:]:
            assert len(other.objects) == len(scenes[0].objects)
            assert len(other.distractors) == len(scenes[0].distractors)
            for a, b in zip(scenes[0].objects + scenes[0].distractors, other.objects + other.distractors,
                            strict=True):
                assert np.array_equal(a.T_world_from_obj, b.T_world_from_obj)
            assert other.table.side_m == scenes[0].table.side_m


def test_the_setting_reaches_the_scene_and_old_splits_resume(clean_fsnet_env):
    assert RenderSettings(touching_probability=0.4).scene_config().touching_probability == 0.4
    assert SceneSettings.generation_defaults()["touching_probability"] == 0.0
    with pytest.raises(ValueError, match="touching_probability"):
        SceneConfig(touching_probability=1.5)


def test_a_touching_pair_renders_as_two_adjacent_masks():
    intrinsics = scaled_intrinsics(REAL275_INTRINSICS, 320, 240)
    shapes = ShapeSource(CATEGORIES, split="test", instances_per_category=5)
    config = SceneConfig(objects=(2, 2), distractors=(0, 0), touching_probability=1.0, camera_distance_m=(0.5, 0.7))
    backend = PyrenderBackend(intrinsics.width, intrinsics.height)
    try:
        renderer = FrameRenderer(SceneSampler(config, CATEGORIES, shapes.pick), intrinsics, FrameSeeds(5),
                                 backend=backend)
        rendered = 0
        for s in range(10):
            scene = renderer.scene(s)
            a, b = (world_hull(o) for o in scene.objects)
            if reference_gap(a, b, SPACING_M) > TOUCH_MAX_M:
                continue  # this pair found no contact
            mask = renderer.render(s, 0).frame.mask
            first, second = mask == 1, mask == 2
            if first.sum() < 20 or second.sum() < 20:
                continue  # one hides the other from this view
            assert (binary_dilation(first, np.ones((5, 5), bool)) & second).any(), "within 2 px"
            rendered += 1
            if rendered == 2:
                break
        assert rendered == 2
    finally:
        backend.close()
