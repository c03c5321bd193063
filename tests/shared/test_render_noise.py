"""The depth sensor model against its own formulas, on synthetic depth images (no rendering)."""

from __future__ import annotations

import numpy as np
import pytest

from fsnet.shared.messages import REAL275_INTRINSICS
from fsnet.shared.render import DepthNoiseConfig, apply_depth_noise

K = REAL275_INTRINSICS.matrix()
H, W = REAL275_INTRINSICS.height, REAL275_INTRINSICS.width
CFG = DepthNoiseConfig()


def plane(z_m: float) -> np.ndarray:
    return np.full((H, W), z_m, dtype=np.float32)


def axial_sigma(z: float) -> float:
    return CFG.axial_base_m + CFG.axial_quadratic_m * (z - CFG.axial_reference_m) ** 2


@pytest.mark.parametrize("z", [0.5, 1.0, 2.0])
def test_axial_noise_on_a_frontal_plane_matches_the_formula(z):
    noisy = apply_depth_noise(plane(z), K, np.random.default_rng(1), CFG)
    inner = noisy[8:-8, 8:-8]
    assert np.all(inner > 0), "a frontal plane in range loses no pixel"
    err = inner.astype(np.float64) - z
    # Quantisation to disparity steps adds a uniform error of width z^2 / (fx B s).
    step = z ** 2 / (K[0, 0] * CFG.baseline_m * CFG.subpixel_steps)
    expected_std = np.sqrt(axial_sigma(z) ** 2 + step ** 2 / 12)
    assert err.std() == pytest.approx(expected_std, rel=0.05)
    assert abs(err.mean()) < 0.1 * expected_std


def test_depth_is_quantised_to_disparity_steps():
    noisy = apply_depth_noise(plane(0.8), K, np.random.default_rng(2), CFG)
    disparity_steps = K[0, 0] * CFG.baseline_m / noisy[noisy > 0].astype(np.float64) * CFG.subpixel_steps
    assert np.allclose(disparity_steps, np.round(disparity_steps), atol=2e-3)


def test_depth_edges_lose_about_edge_dropout_of_their_pixels():
    z = plane(1.0)
    z[:, W // 2:] = 0.6  # a vertical step: the column before it is an edge pixel
    noisy = apply_depth_noise(z, K, np.random.default_rng(3), DepthNoiseConfig(lateral_std_px=0.0))
    edge = noisy[10:-10, W // 2 - 1]
    assert np.mean(edge == 0) == pytest.approx(CFG.edge_dropout, abs=0.08)
    away = noisy[10:-10, W // 2 - 20:W // 2 - 5]
    assert np.mean(away == 0) < 0.002


def incidence_deg(depth_m: np.ndarray) -> np.ndarray:
    """Angle between each pixel's viewing ray and the surface normal, from back-projected neighbours."""
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    z = depth_m.astype(np.float64)
    P = np.stack([(u - K[0, 2]) * z / K[0, 0], (v - K[1, 2]) * z / K[1, 1], z], axis=-1)
    n = np.cross(P[:-1, 1:] - P[:-1, :-1], P[1:, :-1] - P[:-1, :-1])
    ray = P[:-1, :-1]
    cos = np.abs((n * ray).sum(-1)) / (np.linalg.norm(n, axis=-1) * np.linalg.norm(ray, axis=-1))
    return np.degrees(np.arccos(np.clip(cos, 0, 1)))


def test_grazing_surfaces_drop_out_as_the_incidence_ramp_says():
    # A plane tilting away: incidence from ~85 degrees at the top to ~60 at the bottom.
    v = np.arange(H, dtype=np.float32)[:, None]
    steep = np.broadcast_to(0.5 + 0.009 * v, (H, W)).astype(np.float32)
    quiet = DepthNoiseConfig(lateral_std_px=0.0, edge_jump_fraction=1.0)
    noisy = apply_depth_noise(steep, K, np.random.default_rng(4), quiet)
    theta = incidence_deg(steep)[:, :-1]
    ramp = CFG.grazing_end_deg - CFG.grazing_start_deg
    expected_drop = np.clip((theta - CFG.grazing_start_deg) / ramp, 0, 1)
    rows = slice(5, 300)
    dropped = (noisy[:-1, :-2] == 0)[rows].mean(axis=1)
    assert expected_drop[rows].mean(axis=1).max() > 0.8 and expected_drop[rows].mean(axis=1).min() < 0.05
    assert np.abs(dropped - expected_drop[rows].mean(axis=1)).max() < 0.12
    frontal = apply_depth_noise(plane(0.7), K, np.random.default_rng(4), CFG)
    assert np.mean(frontal == 0) < 0.01


def test_out_of_range_and_empty_pixels_have_no_measurement():
    z = plane(5.0)  # beyond max_range_m
    z[:, :100] = 0.0
    noisy = apply_depth_noise(z, K, np.random.default_rng(5), CFG)
    assert not np.any(noisy)


def test_lateral_noise_moves_edges_but_not_flat_regions():
    z = plane(1.0)
    z[200:280, 300:380] = 0.7
    quiet = DepthNoiseConfig(axial_base_m=0.0, axial_quadratic_m=0.0, axial_angle_m=0.0, edge_dropout=0.0,
                             subpixel_steps=1e6)
    noisy = apply_depth_noise(z, K, np.random.default_rng(6), quiet)
    moved = (np.abs(noisy - z) > 0.05) & (noisy > 0)
    assert moved.sum() > 50, "values from across an edge appear next to it"
    assert not moved[:150].any() and not moved[330:].any()


def test_same_generator_state_same_bytes_other_seed_other_noise():
    z = plane(0.9)
    a = apply_depth_noise(z, K, np.random.default_rng(7), CFG)
    b = apply_depth_noise(z, K, np.random.default_rng(7), CFG)
    c = apply_depth_noise(z, K, np.random.default_rng(8), CFG)
    assert a.dtype == np.float32 and a.shape == z.shape
    assert a.tobytes() == b.tobytes()
    assert not np.array_equal(a, c)


def test_bad_parameters_are_rejected_by_name():
    with pytest.raises(ValueError, match="edge_dropout"):
        DepthNoiseConfig(edge_dropout=1.5)
    with pytest.raises(ValueError, match="grazing"):
        DepthNoiseConfig(grazing_start_deg=80, grazing_end_deg=70)
