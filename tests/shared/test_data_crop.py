"""Per-object crop: back-projection, 3D window and sampling against independent geometry."""

from __future__ import annotations

import numpy as np
import pytest

from fsnet.shared.data import CropConfig, ObjectPoints, SkipReason, crop_object, object_points, windowed_points
from fsnet.shared.data.crop import window_radius_m
from fsnet.shared.geometry import intrinsics_matrix, pixel_grid, project_points

H, W = 120, 160
K = intrinsics_matrix(150.0, 140.0, 79.5, 59.5)
# A tilted plane n . p = d in front of the camera.
NORMAL = np.array([0.2, -0.3, 1.0]) / np.linalg.norm([0.2, -0.3, 1.0])
OFFSET_M = 0.9
BOX = (30.3, 20.7, 110.2, 90.5)


def plane_depth() -> np.ndarray:
    """Exact z-depth of the plane at every pixel centre, with holes (0 and NaN) punched in."""
    uv = pixel_grid(H, W)
    rays = np.concatenate([(uv - K[:2, 2]) / np.diag(K)[:2], np.ones((H, W, 1))], axis=-1)
    depth = (OFFSET_M / (rays @ NORMAL)).astype(np.float32)
    depth[40:45, 50:90] = 0.0
    depth[60, 60:70] = np.nan
    return depth


def pixels_in_box(box: tuple[float, float, float, float]) -> np.ndarray:
    """(M, 2) (row, column) of the pixels whose centres satisfy the conventions' box rule, row-major."""
    x1, y1, x2, y2 = box
    v, u = np.mgrid[0:H, 0:W]
    inside = (u >= x1 - 0.5) & (u < x2 - 0.5) & (v >= y1 - 0.5) & (v < y2 - 0.5)
    return np.stack([v[inside], u[inside]], axis=-1)


def test_windowed_points_are_the_valid_box_pixels_back_projected_onto_the_plane():
    depth = plane_depth()
    window = windowed_points(depth, K, BOX, window_radius_m=100.0)
    expected = pixels_in_box(BOX)
    valid = np.isfinite(depth[expected[:, 0], expected[:, 1]]) & (depth[expected[:, 0], expected[:, 1]] > 0)
    np.testing.assert_array_equal(window.pixels_vu, expected[valid])
    # On the plane (float32 depth: 1e-7 relative) and projecting back to their own pixel centres.
    np.testing.assert_allclose(window.points_cam_m @ NORMAL, OFFSET_M, atol=1e-6)
    np.testing.assert_allclose(project_points(window.points_cam_m, K), window.pixels_vu[:, ::-1], atol=1e-9)


def test_window_keeps_exactly_the_points_within_the_radius_of_the_central_median():
    depth = plane_depth()
    radius = 0.12
    everything = windowed_points(depth, K, BOX, window_radius_m=100.0)
    window = windowed_points(depth, K, BOX, window_radius_m=radius, centre_fraction=0.5)
    # Independent centre: the median of points whose pixels lie in the central half-size box.
    x1, y1, x2, y2 = BOX
    cx, cy, hw, hh = (x1 + x2) / 2, (y1 + y2) / 2, (x2 - x1) / 4, (y2 - y1) / 4
    central = pixels_in_box((cx - hw, cy - hh, cx + hw, cy + hh))
    is_central = (everything.pixels_vu[:, None, :] == central[None]).all(-1).any(-1)
    centre = np.median(everything.points_cam_m[is_central], axis=0)
    np.testing.assert_allclose(window.centre_cam_m, centre, atol=1e-12)
    near = np.linalg.norm(everything.points_cam_m - centre, axis=1) <= radius
    assert 0 < near.sum() < len(near)  # the window really cuts
    np.testing.assert_array_equal(window.pixels_vu, everything.pixels_vu[near])


def test_centre_estimate_lies_on_a_foreground_object_and_the_window_cuts_the_background():
    depth = np.full((H, W), 2.0, dtype=np.float32)
    depth[35:85, 55:105] = 0.5  # a fronto-parallel object face, 50 x 50 px
    box = (45.0, 25.0, 115.0, 95.0)  # 40 % more than the object: background on all sides
    window = windowed_points(depth, K, box, window_radius_m=0.3)
    assert window.centre_cam_m[2] == pytest.approx(0.5)
    assert np.all(window.points_cam_m[:, 2] == pytest.approx(0.5))
    assert len(window.points_cam_m) == 50 * 50


def test_sampling_returns_exactly_n_points_without_repeats_when_enough():
    result = object_points(plane_depth(), K, BOX, 500, np.random.default_rng(0), window_radius_m=100.0)
    assert isinstance(result, ObjectPoints)
    assert result.points_cam_m.shape == (500, 3) and result.points_cam_m.dtype == np.float32
    assert result.pixels_vu.shape == (500, 2) and result.pixels_vu.dtype == np.int64
    assert len(np.unique(result.pixels_vu, axis=0)) == 500
    assert result.n_valid > 500


def test_sampling_keeps_every_point_and_repeats_some_when_too_few():
    depth = plane_depth()
    window = windowed_points(depth, K, BOX, window_radius_m=0.05)
    n_valid = len(window.points_cam_m)
    result = object_points(depth, K, BOX, 4 * n_valid + 3, np.random.default_rng(1), window_radius_m=0.05,
                           min_points=1)
    assert result.n_valid == n_valid and len(result.points_cam_m) == 4 * n_valid + 3
    assert {tuple(p) for p in result.pixels_vu} == {tuple(p) for p in window.pixels_vu}
    # Every returned point is the back-projection of its pixel.
    lookup = {tuple(p): q for p, q in zip(window.pixels_vu, window.points_cam_m, strict=True)}
    expected = np.array([lookup[tuple(p)] for p in result.pixels_vu])
    np.testing.assert_allclose(result.points_cam_m, expected, atol=1e-6)


def test_sampling_is_deterministic_given_the_generator():
    depth = plane_depth()
    a = object_points(depth, K, BOX, 300, np.random.default_rng(7), window_radius_m=100.0)
    b = object_points(depth, K, BOX, 300, np.random.default_rng(7), window_radius_m=100.0)
    c = object_points(depth, K, BOX, 300, np.random.default_rng(8), window_radius_m=100.0)
    np.testing.assert_array_equal(a.points_cam_m, b.points_cam_m)
    np.testing.assert_array_equal(a.pixels_vu, b.pixels_vu)
    assert not np.array_equal(a.pixels_vu, c.pixels_vu)


def test_clear_skip_reasons():
    depth = plane_depth()
    rng = np.random.default_rng(0)
    assert object_points(depth, K, (-50, -50, -10, -10), 10, rng, window_radius_m=1.0) \
        == SkipReason.BOX_OUTSIDE_IMAGE
    assert object_points(depth, K, (50.0, 40.0, 90.0, 45.0), 10, rng, window_radius_m=1.0) \
        == SkipReason.FEW_VALID_POINTS  # exactly the hole of zeros
    n_box = len(windowed_points(depth, K, BOX, window_radius_m=100.0).points_cam_m)
    assert object_points(depth, K, BOX, 10, rng, window_radius_m=100.0, min_points=n_box + 1) \
        == SkipReason.FEW_VALID_POINTS
    assert isinstance(object_points(depth, K, BOX, 10, rng, window_radius_m=100.0, min_points=n_box),
                      ObjectPoints)
    assert SkipReason.FEW_VALID_POINTS.message


@pytest.mark.parametrize("kwargs, match", [
    ({"depth_m": np.zeros((H, W, 1), np.float32)}, "depth_m"),
    ({"depth_m": np.zeros((H, W), np.uint16)}, "depth_m"),
    ({"bbox_xyxy": (10, 10, 5, 20)}, "bbox_xyxy"),
    ({"bbox_xyxy": (10, 10, np.nan, 20)}, "bbox_xyxy"),
    ({"bbox_xyxy": (10, 10, 20)}, "bbox_xyxy"),
    ({"n_points": 0}, "n_points"),
    ({"min_points": 0}, "min_points"),
    ({"window_radius_m": 0.0}, "window_radius_m"),
    ({"K": np.eye(4)}, "K"),
])
def test_bad_input_names_the_input(kwargs, match):
    args = {"depth_m": plane_depth(), "K": K, "bbox_xyxy": BOX, "n_points": 10,
            "rng": np.random.default_rng(0), "window_radius_m": 1.0, "min_points": 1} | kwargs
    with pytest.raises(ValueError, match=match):
        object_points(**args)


def test_crop_object_uses_the_category_window_and_config():
    depth = plane_depth()
    config = CropConfig(n_points=64, min_points=8, radius_scale=0.5)
    result = crop_object(depth, K, BOX, "mug", config, np.random.default_rng(0))
    direct = object_points(depth, K, BOX, 64, np.random.default_rng(0),
                           window_radius_m=window_radius_m("mug", 0.5), min_points=8)
    assert result.window_radius_m == pytest.approx(0.5 * np.linalg.norm([0.146, 0.083, 0.114]))
    np.testing.assert_array_equal(result.points_cam_m, direct.points_cam_m)
    with pytest.raises(ValueError, match="n_points"):
        CropConfig(n_points=0)
    with pytest.raises(ValueError, match="centre_fraction"):
        CropConfig(centre_fraction=0.0)
