"""Label exactness: real EGL renders of known objects at known poses against independent geometry.

The references are computed from first principles, never with the renderer: an analytic
ray-box (slab) intersection through every pixel centre for boxes (tests/shared/box_renderer.py),
and a Moller-Trumbore ray caster here for an open mesh. Images are 160 x 120 with REAL275 intrinsics scaled down.

A rasteriser decides a pixel whose centre lies on an edge with its fixed-point subpixel
precision (llvmpipe: 1/256 px), so masks are compared as ``certain <= rendered <= possible``,
where ``certain`` / ``possible`` are hit by the box shrunk / grown by 1/100 px. A half-pixel
convention error would move hundreds of pixels across that band.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from fsnet.shared.geometry import axis_angle_to_matrix, bbox_xyxy_from_mask, invert_transform, make_transform
from fsnet.shared.messages import REAL275_INTRINSICS
from fsnet.shared.render import (
    Camera,
    Light,
    Material,
    PlacedObject,
    PyrenderBackend,
    Scene,
    View,
    scaled_intrinsics,
)
from fsnet.shared.render.labels import annotate_objects
from fsnet.shared.render.regions import image_region
from fsnet.shared.shapes import ObjectShape
from tests.common import assert_close
from tests.shared.box_renderer import pixel_rays, ray_box_depth

INTR = scaled_intrinsics(REAL275_INTRINSICS, 160, 120)
K = INTR.matrix()
IMAGE = image_region(INTR.height, INTR.width)
# An arbitrary camera pose: labels must not depend on where the world frame is.
T_WORLD_FROM_CAM = make_transform(axis_angle_to_matrix(np.array([0.4, -0.2, 0.9])), [0.3, -0.1, 0.5])
WHITE = Material((0.8, 0.8, 0.8, 1.0))


@pytest.fixture(scope="module")
def backend():
    b = PyrenderBackend(INTR.width, INTR.height)
    yield b
    b.close()


#: Object-space margin equivalent to 1/100 px at up to 1 m for these intrinsics.
EDGE_MARGIN_M = 0.01 / K[0, 0]


def assert_mask_matches(rendered: np.ndarray, certain: np.ndarray, possible: np.ndarray, what: str) -> None:
    assert np.all(rendered[certain]), f"{what}: {np.count_nonzero(certain & ~rendered)} pixels missing"
    assert not np.any(rendered & ~possible), f"{what}: {np.count_nonzero(rendered & ~possible)} extra pixels"
    assert np.count_nonzero(possible & ~certain) <= max(3, certain.sum() // 200), f"{what}: edge band wide"


def box_masks(T_cam_from_obj: np.ndarray, size_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels certainly and possibly covered by a box (shrunk / grown by EDGE_MARGIN_M)."""
    size = np.asarray(size_m)
    return (ray_box_depth(T_cam_from_obj, size - 2 * EDGE_MARGIN_M, K, IMAGE) > 0,
            ray_box_depth(T_cam_from_obj, size + 2 * EDGE_MARGIN_M, K, IMAGE) > 0)


def ray_mesh_depth(T_cam_from_obj: np.ndarray, mesh: trimesh.Trimesh) -> np.ndarray:
    """(H, W) z-depth of the nearest hit of each pixel ray with any triangle (Moller-Trumbore), 0 = miss."""
    rays = pixel_rays(K, IMAGE).reshape(-1, 1, 3)
    tri = mesh.triangles @ T_cam_from_obj[:3, :3].T + T_cam_from_obj[:3, 3]  # (F, 3, 3) camera frame
    a, e1, e2 = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    p = np.cross(rays, e2)
    det = np.einsum("rfk,fk->rf", p, e1)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / det
        s = -a  # ray origin is the camera centre
        u = np.einsum("fk,rfk->rf", s, p) * inv
        q = np.cross(s, e1)
        v = np.einsum("rk,fk->rf", rays[:, 0], q) * inv
        t = np.einsum("fk,fk->f", e2, q) * inv
    hit = (np.abs(det) > 1e-15) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
    depth = np.where(hit, t, np.inf).min(axis=1)  # rays have z = 1, so t is the z-depth
    return np.where(np.isfinite(depth), depth, 0.0).reshape(INTR.height, INTR.width)


def box_object(instance_id: int, size_m, T_cam_from_obj: np.ndarray, category: str = "can") -> PlacedObject:
    size = np.asarray(size_m, dtype=np.float64)
    # The renderer caches meshes by mesh_id: the id must name the geometry.
    mesh_id = "test/box/" + "x".join(f"{s:.4f}" for s in size)
    shape = ObjectShape(category, mesh_id, trimesh.creation.box(size), size)
    return PlacedObject(shape, instance_id, T_WORLD_FROM_CAM @ T_cam_from_obj, WHITE)


def view() -> View:
    light = Light("directional", (1.0, 1.0, 1.0), 3.0, T_WORLD_FROM_CAM)
    return View(Camera(INTR, T_WORLD_FROM_CAM), [light])


def pose(axis_angle, t) -> np.ndarray:
    return make_transform(axis_angle_to_matrix(np.asarray(axis_angle, dtype=np.float64)), t)


def test_box_depth_mask_box_and_pose_are_exact(backend):
    T = pose([0.3, -0.5, 0.2], [0.013, -0.021, 0.55])
    obj = box_object(1, [0.09, 0.15, 0.07], T)
    passes = backend.render(Scene(None, [obj]), view())
    expected_depth = ray_box_depth(T, obj.shape.size_m, K, IMAGE)
    certain, possible = box_masks(T, obj.shape.size_m)
    assert certain.sum() > 500
    mask = passes.instance_ids == 1
    assert_mask_matches(mask, certain, possible, "mask")
    assert np.array_equal(passes.depth_m > 0, mask), "depth and mask disagree"
    assert_close(passes.depth_m[certain], expected_depth[certain], atol=1e-5, what="depth")
    (ann,) = annotate_objects([obj], view().camera, passes, handle_min_pixels=10)
    assert ann.visible_pixels == mask.sum()
    assert ann.bbox_xyxy == list(bbox_xyxy_from_mask(mask))
    lo, hi = bbox_xyxy_from_mask(certain), bbox_xyxy_from_mask(possible)
    assert all(h <= a <= l for a, l, h in zip(ann.bbox_xyxy[:2], lo[:2], hi[:2], strict=True))
    assert all(l <= a <= h for a, l, h in zip(ann.bbox_xyxy[2:], lo[2:], hi[2:], strict=True))
    assert ann.visible_fraction == 1.0
    assert_close(ann.rotation, T[:3, :3], atol=1e-12, what="rotation")
    assert_close(ann.translation_m, T[:3, 3], atol=1e-12, what="translation")


def test_occluded_object_visible_fraction_and_silhouette(backend):
    T_back = pose([0.1, 0.7, -0.3], [0.0, 0.0, 0.7])
    T_front = pose([-0.4, 0.2, 0.5], [0.03, 0.01, 0.5])
    back = box_object(1, [0.12, 0.10, 0.10], T_back)
    front = box_object(2, [0.05, 0.06, 0.05], T_front)
    passes = backend.render(Scene(None, [back, front]), view())
    back_certain, back_possible = box_masks(T_back, back.shape.size_m)
    front_certain, front_possible = box_masks(T_front, front.shape.size_m)
    assert np.all(ray_box_depth(T_front, front.shape.size_m, K, IMAGE)[front_possible] < 0.6)  # it is in front
    assert_mask_matches(passes.instance_ids == 2, front_certain, front_possible, "front")
    assert_mask_matches(passes.instance_ids == 1, back_certain & ~front_possible,
                        back_possible & ~front_certain, "back")
    alone = passes.silhouettes[0].in_image(INTR.height, INTR.width)
    assert_mask_matches(alone, back_certain, back_possible, "back alone")
    anns = annotate_objects([back, front], view().camera, passes, handle_min_pixels=10)
    assert 0.2 < anns[0].visible_fraction < 0.95  # really occluded
    assert anns[0].visible_fraction == np.count_nonzero(passes.instance_ids == 1) / alone.sum()
    assert anns[1].visible_fraction == 1.0


def test_truncation_counts_as_not_visible(backend):
    """The silhouette extends beyond the image (3x canvas), so a cut-off object is partly visible."""
    T = pose([0.2, 0.3, 0.1], [0.2, 0.0, 0.45])  # centre projects near the right border
    obj = box_object(1, [0.1, 0.1, 0.1], T)
    passes = backend.render(Scene(None, [obj]), view())
    certain, possible = box_masks(T, obj.shape.size_m)
    # The whole silhouette: the same analytic rays through the pixel centres of the 3x canvas.
    canvas_u, canvas_v = np.meshgrid(np.arange(-INTR.width, 2 * INTR.width, dtype=np.float64),
                                     np.arange(-INTR.height, 2 * INTR.height, dtype=np.float64))
    rays = np.stack([(canvas_u - K[0, 2]) / K[0, 0], (canvas_v - K[1, 2]) / K[1, 1],
                     np.ones(canvas_u.shape)], -1)
    R, t = T[:3, :3], T[:3, 3]
    origin, direction = -R.T @ t, rays @ R

    def canvas_hits(half: np.ndarray) -> int:
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (-half - origin) / direction, (half - origin) / direction
        return int(np.count_nonzero(np.nanmax(np.minimum(t1, t2), -1) <= np.nanmin(np.maximum(t1, t2), -1)))

    full_lo, full_hi = (canvas_hits(obj.shape.size_m / 2 + m) for m in (-EDGE_MARGIN_M, EDGE_MARGIN_M))
    assert possible.sum() < full_lo  # really cut off by the image border
    assert full_lo <= passes.silhouettes[0].pixel_count <= full_hi
    (ann,) = annotate_objects([obj], view().camera, passes, handle_min_pixels=10)
    assert certain.sum() / full_hi <= ann.visible_fraction <= possible.sum() / full_lo
    assert ann.visible_fraction == ann.visible_pixels / passes.silhouettes[0].pixel_count


def test_open_and_inside_out_meshes_render_without_holes(backend):
    """pyrender culls back faces in its depth and id passes; the adapter must keep both sides."""
    size = np.array([0.1, 0.08, 0.1])
    box = trimesh.creation.box(size)
    open_box = box.copy()
    open_box.update_faces(open_box.face_normals[:, 1] < 0.5)  # drop the top (+Y) face: an open tray
    inside_out = box.copy()
    inside_out.invert()
    T = pose([-1.0, 0.2, 0.1], [0.0, 0.0, 0.5])  # looking into the tray from above its opening
    for mesh in (open_box, inside_out):
        shape = ObjectShape("bowl", f"test/{id(mesh)}", mesh, size)
        obj = PlacedObject(shape, 1, T_WORLD_FROM_CAM @ T, WHITE)
        passes = backend.render(Scene(None, [obj]), view())
        expected = ray_mesh_depth(T, mesh)
        hit = expected > 0
        rendered = passes.instance_ids == 1
        assert hit.sum() > 300
        # Culled faces would open holes of hundreds of pixels; allow only edge-decided pixels.
        assert np.count_nonzero(rendered != hit) <= 3, "holes or extra pixels in the id pass"
        both = hit & rendered
        inner = both & (np.abs(passes.depth_m - expected) < 1e-5)
        assert inner.sum() >= both.sum() - 6, "depth differs from the ray cast"


def test_mug_handle_visibility_follows_the_view(backend):
    body = trimesh.creation.box([0.08, 0.09, 0.08])
    handle = trimesh.creation.box([0.03, 0.05, 0.02])
    handle.apply_translation([0.055, 0.0, 0.0])
    mesh = trimesh.util.concatenate([body, handle])
    handle_faces = np.arange(len(mesh.faces)) >= len(body.faces)
    mesh.apply_translation(-mesh.bounds.mean(axis=0))
    size = mesh.bounds[1] - mesh.bounds[0]
    shape = ObjectShape("mug", "test/mug", mesh, size, handle_faces=handle_faces)
    # Camera looking along object -X (handle side facing it), then along +X (handle behind the body).
    # Columns are the object axes in the camera frame: object +X toward the camera (-Z), or away (+Z).
    facing = make_transform(np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]), [0.0, 0.0, 0.5])
    hidden = make_transform(np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]), [0.0, 0.0, 0.5])
    results = {}
    for name, T in (("facing", facing), ("hidden", hidden)):
        obj = PlacedObject(shape, 1, T_WORLD_FROM_CAM @ T, WHITE)
        passes = backend.render(Scene(None, [obj]), view())
        (ann,) = annotate_objects([obj], view().camera, passes, handle_min_pixels=10)
        results[name] = ann
        # Handle pixels are part of the mug's instance, never their own.
        assert not np.any(passes.handle & (passes.instance_ids != 1))
    assert results["facing"].handle_visible is True
    assert results["hidden"].handle_visible is False
    assert results["hidden"].category == "mug"


def test_camera_pose_label_matches_world_poses(backend):
    T = pose([0.0, 1.0, 0.0], [0.0, 0.05, 0.6])
    obj = box_object(1, [0.05, 0.05, 0.05], T)
    cam = view().camera
    assert_close(cam.T_cam_from_world() @ obj.T_world_from_obj, T, atol=1e-12)
    assert_close(invert_transform(cam.T_cam_from_world()), T_WORLD_FROM_CAM, atol=1e-12)
