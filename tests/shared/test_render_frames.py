"""Whole frames: every procedural category and a user mesh through the real sampler and EGL renderer.

160 x 120 images (REAL275 scaled); one backend per module (one GL context per process in
real use).
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from fsnet.shared.categories import CATEGORIES
from fsnet.shared.geometry import bbox_xyxy_from_mask, box_corners_cam, project_points
from fsnet.shared.messages import REAL275_INTRINSICS, encode_frame
from fsnet.shared.render import (
    DepthNoiseConfig,
    FrameRenderer,
    FrameSeeds,
    NothingFitsError,
    PyrenderBackend,
    SceneConfig,
    SceneSampler,
    check_render_intrinsics,
    scaled_intrinsics,
)
from fsnet.shared.render.placement import footprint_radius_m
from fsnet.shared.shapes import ShapeSource

INTR = scaled_intrinsics(REAL275_INTRINSICS, 160, 120)


@pytest.fixture(scope="module")
def backend():
    b = PyrenderBackend(INTR.width, INTR.height)
    yield b
    b.close()


def frame_renderer(backend, categories=CATEGORIES, seed=0, worker=0, noise=None, shapes=None, **config):
    shapes = shapes or ShapeSource(categories, split="train", instances_per_category=50)
    sampler = SceneSampler(SceneConfig(**config), categories, shapes.pick)
    return FrameRenderer(sampler, INTR, FrameSeeds(seed, worker), views_per_scene=2, noise=noise,
                         backend=backend)


def check_labels_against_pixels(frame) -> None:
    """Every annotation agrees with the frame's own mask, depth and intrinsics."""
    K = frame.meta.intrinsics.matrix()
    ids = {o.instance_id for o in frame.meta.objects}
    assert set(np.unique(frame.mask)) <= ids | {0}
    for obj in frame.meta.objects:
        mine = frame.mask == obj.instance_id
        assert obj.visible_pixels == mine.sum()
        box = bbox_xyxy_from_mask(mine)
        assert obj.bbox_xyxy == (list(box) if box is not None else None)
        assert 0.0 <= obj.visible_fraction <= 1.0
        if obj.visible_pixels:
            corners = box_corners_cam(obj.rotation_matrix(), np.asarray(obj.translation_m),
                                      np.asarray(obj.size_m))
            uv = project_points(corners, K)
            x1, y1, x2, y2 = obj.bbox_xyxy
            # The visible pixels lie inside the projection of the object's 3D box.
            assert uv[:, 0].min() - 1 <= x1 and x2 - 1 <= uv[:, 0].max() + 1
            assert uv[:, 1].min() - 1 <= y1 and y2 - 1 <= uv[:, 1].max() + 1


@pytest.mark.parametrize("category", CATEGORIES)
def test_every_category_renders_with_consistent_labels(backend, category):
    renderer = frame_renderer(backend, categories=[category], objects=(2, 3), distractors=(0, 1))
    seen = 0
    for scene_index in range(2):
        frame = renderer.render(scene_index, 0, stamp_ns=0).frame
        assert {o.category for o in frame.meta.objects} == {category}
        assert all(o.mesh_id.startswith(f"procedural/{category}/") for o in frame.meta.objects)
        check_labels_against_pixels(frame)
        # Noise off: every object pixel has the depth of a surface in front of the camera.
        assert np.all(frame.depth[frame.mask > 0] > 0.05)
        if category == "mug":
            assert all(o.handle_visible is not None for o in frame.meta.objects)
        else:
            assert all(o.handle_visible is None for o in frame.meta.objects)
        seen += sum(o.visible_pixels > 0 for o in frame.meta.objects)
    assert seen >= 2, "the camera looks at the objects"


def test_same_seed_same_bytes_in_any_order_other_seed_or_worker_differs(backend):
    a = frame_renderer(backend, seed=3, noise=DepthNoiseConfig())
    first = [encode_frame(a.render(s, v, stamp_ns=0).frame) for s, v in ((0, 0), (0, 1), (1, 0))]
    b = frame_renderer(backend, seed=3, noise=DepthNoiseConfig())
    assert encode_frame(b.render(1, 0, stamp_ns=0).frame) == first[2]  # random access: no hidden state
    assert encode_frame(b.render(0, 1, stamp_ns=0).frame) == first[1]
    other_seed = frame_renderer(backend, seed=4, noise=DepthNoiseConfig()).render(0, 0, stamp_ns=0).frame
    other_worker = frame_renderer(backend, seed=3, worker=1, noise=DepthNoiseConfig()).render(
        0, 0, stamp_ns=0).frame
    assert encode_frame(other_seed) != first[0] and encode_frame(other_worker) != first[0]


def test_views_of_a_scene_share_its_objects(backend):
    r = frame_renderer(backend, objects=(3, 3))
    v0, v1 = (r.render(5, v, stamp_ns=0) for v in (0, 1))
    assert [o.mesh_id for o in v0.frame.meta.objects] == [o.mesh_id for o in v1.frame.meta.objects]
    assert not np.allclose(v0.T_world_from_cam, v1.T_world_from_cam)
    # The object's pose in the world is the same in both views.
    for a, b in zip(v0.frame.meta.objects, v1.frame.meta.objects, strict=True):
        Ta, Tb = np.eye(4), np.eye(4)
        Ta[:3, :3], Ta[:3, 3] = a.rotation_matrix(), a.translation_m
        Tb[:3, :3], Tb[:3, 3] = b.rotation_matrix(), b.translation_m
        np.testing.assert_allclose(v0.T_world_from_cam @ Ta, v1.T_world_from_cam @ Tb, atol=1e-9)


def check_placement(scene, config: SceneConfig) -> None:
    """Every object touches the table, inside the placement disc, its footprint clear of the others'."""
    discs = []
    for obj in scene.objects:
        T = obj.T_world_from_obj
        world = np.asarray(obj.shape.mesh.vertices) @ T[:3, :3].T + T[:3, 3]
        assert world[:, 2].min() == pytest.approx(0.0, abs=1e-9), "resting on the table"
        discs.append((T[0, 3], T[1, 3], footprint_radius_m(obj.shape.size_m, T[:3, :3])))
        assert np.hypot(T[0, 3], T[1, 3]) + discs[-1][2] <= config.placement_radius_m + 1e-9
    for i, (xi, yi, ri) in enumerate(discs):
        for xj, yj, rj in discs[i + 1:]:
            assert np.hypot(xi - xj, yi - yj) >= ri + rj + config.footprint_gap_m - 1e-9


def test_scenes_stand_objects_on_the_table_without_overlap():
    shapes = ShapeSource(CATEGORIES, split="test", instances_per_category=20)
    config = SceneConfig(objects=(5, 5), tilt_probability=0.5)
    sampler = SceneSampler(config, CATEGORIES, shapes.pick)
    seeds = FrameSeeds(11)
    for s in range(15):
        scene = sampler.sample_scene(seeds.scene_rng(s))
        check_placement(scene, config)
        view = sampler.sample_view(seeds.view_rng(s, 0), scene, INTR)
        centroid = np.mean([o.T_world_from_obj[:3, 3] for o in scene.objects], axis=0)
        distance = np.linalg.norm(view.camera.T_world_from_cam[:3, 3] - centroid)
        assert config.camera_distance_m[0] - 0.2 < distance < config.camera_distance_m[1] + 0.2
        assert view.camera.T_world_from_cam[2, 3] > 0, "the camera is above the table"


def test_user_mesh_in_centimetres(backend, tmp_path):
    folder = tmp_path / "meshes" / "can"
    folder.mkdir(parents=True)
    tin = trimesh.creation.cylinder(radius=3.5, height=12.0, sections=48)  # centimetres, axis Z
    tin.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))  # axis -> +Y
    tin.export(folder / "tin.obj")
    shapes = ShapeSource(["can"], user_dir=tmp_path / "meshes", units="cm")
    renderer = frame_renderer(backend, categories=["can"], shapes=shapes, objects=(2, 2))
    frame = renderer.render(0, 0, stamp_ns=0).frame
    # One mesh, two instances (instance-level data): each has its own id and pixels.
    assert [o.instance_id for o in frame.meta.objects] == [1, 2]
    assert all(o.visible_pixels > 0 for o in frame.meta.objects)
    for obj in frame.meta.objects:
        assert obj.mesh_id == "user/can/tin"
        np.testing.assert_allclose(obj.size_m, [0.07, 0.12, 0.07], atol=1e-3)
    check_labels_against_pixels(frame)


def test_a_mesh_too_big_for_the_table_is_named(tmp_path):
    folder = tmp_path / "meshes" / "bowl"
    folder.mkdir(parents=True)
    trimesh.creation.box([200.0, 80.0, 200.0]).export(folder / "basin.stl")  # millimetres read as metres
    shapes = ShapeSource(["bowl"], user_dir=tmp_path / "meshes", units="m")
    sampler = SceneSampler(SceneConfig(), ["bowl"], shapes.pick)
    with pytest.raises(NothingFitsError, match="user/bowl/basin"):
        sampler.sample_scene(FrameSeeds(0).scene_rng(0))


@pytest.mark.parametrize("field, value, match", [("fx", 5.0, "fx=5.0"), ("cx", 900.0, "principal point"),
                                                 ("fy", 2000.0, "fx/fy")])
def test_absurd_intrinsics_are_named(field, value, match):
    with pytest.raises(ValueError, match=match):
        check_render_intrinsics(REAL275_INTRINSICS.model_copy(update={field: value}))


def test_seed_streams_are_distinct_and_32_bit():
    seeds = [FrameSeeds(7, w) for w in range(4)]
    states = {tuple(s.scene_rng(i).integers(0, 2 ** 62, 4)) for s in seeds for i in range(5)}
    states |= {tuple(s.view_rng(i, v).integers(0, 2 ** 62, 4))
               for s in seeds for i in range(5) for v in range(3)}
    assert len(states) == 4 * 5 + 4 * 5 * 3
    with pytest.raises(ValueError, match="seed"):
        FrameSeeds(2 ** 32 + 5, 2)  # would alias seed 5, worker 1's views
