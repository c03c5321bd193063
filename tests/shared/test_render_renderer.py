"""The renderer seam: FrameRenderer makes labelled frames with any Renderer, here one without GL.

The backend is tests/shared/box_renderer.py (shapes as boxes, exact ray casting in NumPy). The
frames are checked against closed-form geometry and against their own pixels, so the labels,
the sensor model's hook and the determinism of the core are shown not to depend on pyrender.
"""

from __future__ import annotations

import numpy as np
import trimesh

from fsnet.shared.categories import CATEGORIES
from fsnet.shared.geometry import bbox_xyxy_from_mask, make_transform
from fsnet.shared.messages import REAL275_INTRINSICS, encode_frame
from fsnet.shared.render import (
    Camera,
    DepthNoiseConfig,
    FrameRenderer,
    FrameSeeds,
    Material,
    PlacedObject,
    Renderer,
    Scene,
    SceneConfig,
    SceneSampler,
    Table,
    View,
    scaled_intrinsics,
)
from fsnet.shared.shapes import ObjectShape, ShapeSource
from tests.common import assert_close
from tests.shared.box_renderer import BoxRenderer

INTR = scaled_intrinsics(REAL275_INTRINSICS, 160, 120)
BACKEND: Renderer = BoxRenderer()


def frame_renderer(seed: int = 3, noise: DepthNoiseConfig | None = None) -> FrameRenderer:
    shapes = ShapeSource(CATEGORIES, split="train", instances_per_category=3)
    sampler = SceneSampler(SceneConfig(objects=(3, 5), distractors=(1, 2)), CATEGORIES, shapes.pick)
    return FrameRenderer(sampler, INTR, FrameSeeds(seed), backend=BACKEND, views_per_scene=2, noise=noise)


def test_a_box_seen_from_straight_above_gives_the_closed_form_frame():
    # A 7 x 12 x 8 cm box stands upright (object +Y along world +Z) at the origin; the camera looks
    # straight down from 0.7 m, so only the top face shows, 0.58 m away, over a table 0.7 m away.
    size = np.array([0.07, 0.12, 0.08])
    R_world_from_obj = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])
    box = PlacedObject(ObjectShape("can", "test/box", trimesh.creation.box(size), size), 1,
                       make_transform(R_world_from_obj, [0.0, 0.0, size[1] / 2]), Material((1.0, 0.0, 0.0, 1.0)))
    table = Table(2.0, np.zeros((2, 2, 3), dtype=np.uint8), 1.0, Material((0.0, 0.0, 1.0, 1.0)))
    R_world_from_cam = np.diag([1.0, -1.0, -1.0])  # OpenCV axes: x right, y down, z into the table
    view = View(Camera(INTR, make_transform(R_world_from_cam, [0.0, 0.0, 0.7])), lights=[])
    unused = SceneSampler(SceneConfig(), ["can"], ShapeSource(["can"], instances_per_category=1).pick)
    renderer = FrameRenderer(unused, INTR, FrameSeeds(0), backend=BACKEND)

    frame, silhouettes = renderer.render_view(Scene(table, [box]), view, np.random.default_rng(0), seq=7)

    K = INTR.matrix()
    v, u = np.mgrid[0:INTR.height, 0:INTR.width]
    top_m = 0.7 - size[1]
    top = (np.abs((u - K[0, 2]) * top_m / K[0, 0]) <= size[0] / 2) & \
          (np.abs((v - K[1, 2]) * top_m / K[1, 1]) <= size[2] / 2)
    assert 100 < top.sum() < 1000
    np.testing.assert_array_equal(frame.mask, top.astype(np.uint8))
    np.testing.assert_allclose(frame.depth, np.where(top, top_m, 0.7), rtol=1e-6)
    np.testing.assert_array_equal(frame.rgb, np.where(top[..., None], [255, 0, 0], [0, 0, 255]))
    (label,) = frame.meta.objects
    assert (label.instance_id, label.category, label.mesh_id, frame.meta.seq) == (1, "can", "test/box", 7)
    assert_close(label.translation_m, [0.0, 0.0, 0.7 - size[1] / 2], atol=1e-12)
    assert_close(label.rotation_matrix(), R_world_from_cam.T @ R_world_from_obj, atol=1e-12)
    assert_close(label.size_m, size)
    assert label.bbox_xyxy == list(bbox_xyxy_from_mask(top))
    assert label.visible_pixels == top.sum() and label.visible_fraction == 1.0
    np.testing.assert_array_equal(silhouettes[0].in_image(INTR.height, INTR.width), top)


def test_sampled_scenes_flow_through_frame_renderer_with_labels_of_their_own_pixels():
    clean, again, noisy = frame_renderer(), frame_renderer(), frame_renderer(noise=DepthNoiseConfig())
    for scene_index in range(3):
        rendered = clean.render(scene_index, 1, stamp_ns=0)
        frame = rendered.frame
        scene = clean.scene(scene_index)
        assert [o.instance_id for o in frame.meta.objects] == [o.instance_id for o in scene.objects]
        assert set(np.unique(frame.mask)) <= {o.instance_id for o in scene.objects} | {0}
        T_cam_from_world = np.linalg.inv(rendered.T_world_from_cam)
        for label, obj, silhouette in zip(frame.meta.objects, scene.objects, rendered.silhouettes, strict=True):
            mine = frame.mask == label.instance_id
            assert label.visible_pixels == mine.sum()
            box = bbox_xyxy_from_mask(mine)
            assert label.bbox_xyxy == (list(box) if box is not None else None)
            # Visible pixels are part of the object alone, and the fraction is their share of it.
            assert not np.any(mine & ~silhouette.in_image(INTR.height, INTR.width))
            assert label.visible_fraction == (mine.sum() / silhouette.pixel_count if silhouette.pixel_count else 0)
            assert_close(label.translation_m, (T_cam_from_world @ obj.T_world_from_obj)[:3, 3], atol=1e-9)
        assert np.all(frame.depth[frame.mask > 0] > 0)
        # The sensor model runs on the depth the backend hands over, and only it differs.
        with_noise = noisy.render(scene_index, 1, stamp_ns=0).frame
        np.testing.assert_array_equal(with_noise.mask, frame.mask)
        assert with_noise.meta.objects == frame.meta.objects
        assert not np.array_equal(with_noise.depth, frame.depth)
        assert encode_frame(again.render(scene_index, 1, stamp_ns=0).frame) == encode_frame(frame)
