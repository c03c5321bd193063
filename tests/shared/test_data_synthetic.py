"""Analytic frames: depth, mask and annotations agree with the boxes and the plane they were made from."""

from __future__ import annotations

import numpy as np

from fsnet.shared.data.synthetic import BoxObject, render_boxes, table_scene
from fsnet.shared.geometry import bbox_xyxy_from_mask, depth_to_points, project_points
from fsnet.shared.messages import Intrinsics

CAMERA = Intrinsics(fx=295.5, fy=295.08, cx=161.26, cy=122.06, width=320, height=240)


def test_every_pixel_lies_on_its_box_or_on_the_table():
    frame = table_scene(CAMERA, np.random.default_rng(0), n_objects=3)
    K = CAMERA.matrix()
    for annotation in frame.meta.objects:
        points, _ = depth_to_points(frame.depth_m, K, frame.mask == annotation.instance_id)
        obj = (points - annotation.translation_m) @ annotation.rotation_matrix()
        gap = 0.5 * np.asarray(annotation.size_m) - np.abs(obj)
        # On the surface: inside on every axis, on a face along one (float32 depth at ~1 m: 1e-7 relative).
        assert gap.min() > -1e-6 and np.abs(gap.min(axis=1)).max() < 1e-6
        assert annotation.bbox_xyxy == list(bbox_xyxy_from_mask(frame.mask == annotation.instance_id))
        assert annotation.visible_pixels == int((frame.mask == annotation.instance_id).sum())
        centre_uv = project_points(np.asarray(annotation.translation_m)[None], K)[0]
        x1, y1, x2, y2 = annotation.bbox_xyxy
        assert x1 - 0.5 <= centre_uv[0] < x2 - 0.5 and y1 - 0.5 <= centre_uv[1] < y2 - 0.5
    table, _ = depth_to_points(frame.depth_m, K, frame.mask == 0)
    # All table points are coplanar: the smallest singular value of the centred cloud vanishes.
    assert np.linalg.svd(table - table.mean(0), compute_uv=False)[-1] / np.sqrt(len(table)) < 1e-6


def test_occlusion_lowers_the_visible_fraction_of_the_box_behind():
    near = BoxObject("camera", np.array([0.1, 0.1, 0.1]), np.eye(3), np.array([0.0, 0.0, 0.6]))
    far = BoxObject("laptop", np.array([0.2, 0.2, 0.2]), np.eye(3), np.array([0.0, 0.0, 1.0]))
    frame = render_boxes(CAMERA, [near, far], plane=None)
    assert frame.meta.objects[0].visible_fraction == 1.0
    assert 0.0 < frame.meta.objects[1].visible_fraction < 1.0
    # The near box's front face is at z = 0.55 exactly.
    assert np.all(frame.depth_m[frame.mask == 1] == np.float32(0.55))
    assert np.all(frame.depth_m[frame.mask == 0] == 0.0)  # no plane: nothing else was hit
