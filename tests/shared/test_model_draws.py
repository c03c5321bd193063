"""Explicit draws (shared/model/draws.py) and test-time averaging (shared/model/averaging.py)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from fsnet.shared.model.averaging import average_draws, mean_rotation
from fsnet.shared.model.draws import averaging_draws, random_draws, seeded_draws
from fsnet.shared.model.gcn3d import build_hierarchy
from fsnet.shared.model.selection import select_object_points


def test_seeded_draws_are_a_function_of_the_seed_alone():
    a = seeded_draws([3, 4], 64, 4, "cpu")
    b = seeded_draws([9, 4, 3], 64, 4, "cpu")
    assert [p.shape for p in a.pool] == [(2, 64), (2, 16)] and a.select.shape == (2, 64)
    assert torch.equal(a.select[0], b.select[2]) and torch.equal(a.pool[1][1], b.pool[1][1])
    assert not torch.equal(a.select[0], a.select[1])


def test_averaging_draws_are_object_major():
    d = averaging_draws(batch=3, draws_per_object=2, seed=7, n_points=32, pool_rate=4, device="cpu")
    seeds = seeded_draws([7, 8], 32, 4, "cpu")
    assert d.select.shape == (6, 32) and d.pool[1].shape == (6, 8)
    for b in range(3):
        for k in range(2):
            assert torch.equal(d.select[2 * b + k], seeds.select[k])
            assert torch.equal(d.pool[0][2 * b + k], seeds.pool[0][k])


def test_random_draws_differ_per_row_and_follow_the_generator():
    a = random_draws(4, 32, 4, "cpu", torch.Generator().manual_seed(1))
    b = random_draws(4, 32, 4, "cpu", torch.Generator().manual_seed(1))
    assert torch.equal(a.select, b.select) and not torch.equal(a.select[0], a.select[1])


def _random_rotations(n: int, seed: int) -> np.ndarray:
    return Rotation.random(n, random_state=seed).as_matrix()


def test_mean_rotation_matches_scipys_quaternion_mean():
    """scipy's Rotation.mean (Markley's eigenvector method) minimises the same chordal distance."""
    rng = np.random.default_rng(0)
    for trial in range(20):
        centre = Rotation.random(random_state=trial)
        spread = Rotation.from_rotvec(rng.normal(scale=0.3, size=(8, 3)))
        rotations = (centre * spread).as_matrix()
        ours = mean_rotation(torch.from_numpy(rotations)[None])[0].numpy()
        reference = Rotation.from_matrix(rotations).mean().as_matrix()
        np.testing.assert_allclose(ours, reference, atol=1e-9)
        assert np.linalg.det(ours) == pytest.approx(1.0)


def test_mean_of_identical_rotations_is_that_rotation():
    r = torch.from_numpy(_random_rotations(5, 1))
    np.testing.assert_allclose(mean_rotation(r[:, None].expand(5, 4, 3, 3)).numpy(), r.numpy(), atol=1e-12)


def test_average_draws_groups_rows_per_object():
    rotation = torch.from_numpy(_random_rotations(6, 2))
    translation = torch.arange(18, dtype=torch.float64).reshape(6, 3)
    size = translation + 1
    avg = average_draws(rotation, translation, size, draws_per_object=3)
    assert avg.rotation.shape == (2, 3, 3)
    np.testing.assert_allclose(avg.translation_m.numpy(), [[3, 4, 5], [12, 13, 14]])
    np.testing.assert_allclose(avg.size_m.numpy(), [[4, 5, 6], [13, 14, 15]])
    np.testing.assert_allclose(avg.rotation[1].numpy(), mean_rotation(rotation[3:][None])[0].numpy())


def test_equal_draws_rank_the_lower_index_first():
    # Four values, sixteen points each: the pooling keeps the 16 lowest-indexed points of the smallest draw,
    # and the heads take the marked points of the largest draw from the lowest index up (ONNX's TopK order).
    draws = (torch.arange(64) % 4).float()[None]
    points = torch.randn(1, 64, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    hierarchy = build_hierarchy(points, 10, 4, "torch", (draws, draws[:, :16]))
    assert torch.equal(hierarchy.kept[0], torch.arange(0, 64, 4)[None])
    selection = select_object_points(points, torch.ones(1, 64, dtype=torch.bool), torch.zeros(1, 64), 16, 4,
                                     draws / 4)
    assert torch.equal(selection.index, torch.arange(3, 64, 4)[None])
