"""Rigid perturbation, point jitter and the whole online augmentation: labels stay consistent with points."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from fsnet.shared.augment import (
    AugmentConfig,
    BatchAugmenter,
    DeformConfig,
    PointJitterConfig,
    RigidPerturbConfig,
    apply_rigid_perturbation,
    axis_angle_to_matrix,
    jitter_points,
    points_cam_to_obj,
    points_obj_to_cam,
    sample_rigid_perturbations,
)
from fsnet.shared.categories import CATEGORIES
from fsnet.shared.data import SampleConfig, collate, samples_from_frame
from fsnet.shared.data.synthetic import table_scene
from fsnet.shared.geometry import axis_angle_to_matrix as axis_angle_to_matrix_np
from fsnet.shared.geometry import geodesic_angle_deg
from fsnet.shared.messages import Intrinsics
from tests.shared.test_augment_cage import assert_tight_box, box_surface, posed_batch

NO_JITTER = PointJitterConfig(sigma_m=0.0)


def mixed_batch(seed: int, per_category: int = 6) -> dict[str, torch.Tensor]:
    """Box-surface objects of every category in one float64 batch."""
    rng = np.random.default_rng(seed)
    parts = [posed_batch(c, box_surface(), per_category, rng) for c in CATEGORIES]
    return {k: torch.cat([p[k] for p in parts]) for k in parts[0]}


@pytest.mark.parametrize("pivot", ["camera", "object"])
def test_perturbed_labels_map_object_points_onto_the_perturbed_points(pivot):
    batch = mixed_batch(0)
    points_obj = points_cam_to_obj(batch["points"], batch["rotation"], batch["translation_m"])
    config = RigidPerturbConfig(max_angle_deg=30.0, pivot=pivot)
    delta_R, delta_t = sample_rigid_perturbations(36, config, torch.Generator().manual_seed(1), torch.float64)
    points, rotation, translation = apply_rigid_perturbation(batch["points"], batch["rotation"],
                                                             batch["translation_m"], delta_R, delta_t, pivot)
    # Every point of the crop (object and background) obeys the new labels: R' p_obj + t' = p'.
    torch.testing.assert_close(points_obj_to_cam(points_obj, rotation, translation), points,
                               atol=1e-12, rtol=0)
    eye = torch.eye(3, dtype=torch.float64).expand(36, 3, 3)
    torch.testing.assert_close(rotation.transpose(1, 2) @ rotation, eye, atol=1e-12, rtol=0)
    assert torch.allclose(torch.linalg.det(rotation), torch.ones(36, dtype=torch.float64))
    if pivot == "camera":
        expected = batch["points"] @ delta_R.transpose(1, 2) + delta_t[:, None]
    else:
        centre = batch["translation_m"][:, None]
        expected = (batch["points"] - centre) @ delta_R.transpose(1, 2) + centre + delta_t[:, None]
    torch.testing.assert_close(points, expected, atol=1e-12, rtol=0)


def test_perturbations_stay_within_their_ranges():
    config = RigidPerturbConfig(max_angle_deg=15.0, max_shift_m=(0.02, 0.03, 0.05))
    generator = torch.Generator().manual_seed(2)
    delta_R, delta_t = sample_rigid_perturbations(4000, config, generator, torch.float64)
    angle = geodesic_angle_deg(np.eye(3), delta_R.numpy())
    assert angle.max() <= 15.0 + 1e-9 and angle.max() > 14.5
    assert bool((delta_t.abs() <= torch.tensor([0.02, 0.03, 0.05], dtype=torch.float64)).all())
    off_R, off_t = sample_rigid_perturbations(5, RigidPerturbConfig(probability=0.0),
                                              torch.Generator().manual_seed(2), torch.float64)
    torch.testing.assert_close(off_R, torch.eye(3, dtype=torch.float64).expand(5, 3, 3))
    assert bool((off_t == 0).all())
    with pytest.raises(ValueError, match="pivot"):
        RigidPerturbConfig(pivot="world")


def test_axis_angle_matches_the_numpy_geometry():
    axis_angle = np.random.default_rng(3).normal(size=(50, 3))
    np.testing.assert_allclose(axis_angle_to_matrix(torch.from_numpy(axis_angle)).numpy(),
                               axis_angle_to_matrix_np(axis_angle), atol=1e-12)
    torch.testing.assert_close(axis_angle_to_matrix(torch.zeros(1, 3, dtype=torch.float64))[0],
                               torch.eye(3, dtype=torch.float64))


def test_point_jitter_is_gaussian_and_clipped():
    points = torch.zeros(4, 20000, 3, dtype=torch.float64)
    config = PointJitterConfig(sigma_m=0.001, clip_m=0.003)
    jittered = jitter_points(points, config, torch.Generator().manual_seed(4))
    assert jittered.abs().max() <= 0.003
    assert abs(float(jittered.std()) - 0.001) < 0.00005  # 240000 draws, clip at 3 sigma shrinks std 1.5 %


def test_augmented_batch_keeps_exact_labels_for_every_category():
    batch = mixed_batch(5)
    augment = BatchAugmenter(AugmentConfig(deform=DeformConfig(probability=1.0), jitter=NO_JITTER))
    out = augment(batch, torch.Generator().manual_seed(6))
    assert_tight_box(out["points"], out["seg"], out["rotation"], out["translation_m"], out["size_m"])
    assert not torch.allclose(out["rotation"], batch["rotation"])  # the perturbation happened
    assert torch.equal(out["seg"], batch["seg"]) and torch.equal(out["category"], batch["category"])
    # The background moved rigidly with the crop: its pairwise distances are unchanged.
    background = batch["seg"][0] == 0
    before, after = batch["points"][0, background], out["points"][0, background]
    def distances(x: torch.Tensor) -> torch.Tensor:
        return (x[:, None] - x[None]).norm(dim=-1)

    torch.testing.assert_close(distances(after), distances(before), atol=1e-12, rtol=0)


def test_augmentation_is_deterministic_per_seed_and_jitter_is_bounded():
    batch = mixed_batch(7)
    augment = BatchAugmenter()
    a = augment(batch, torch.Generator().manual_seed(8))
    b = augment(batch, torch.Generator().manual_seed(8))
    c = augment(batch, torch.Generator().manual_seed(9))
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not torch.equal(a["points"], c["points"])
    quiet = BatchAugmenter(AugmentConfig(jitter=NO_JITTER))(batch, torch.Generator().manual_seed(8))
    assert float((a["points"] - quiet["points"]).abs().max()) <= PointJitterConfig().clip_m + 1e-12
    torch.testing.assert_close(a["size_m"], quiet["size_m"])


def test_augmenting_collated_training_samples():
    camera = Intrinsics(fx=295.5, fy=295.08, cx=161.26, cy=122.06, width=320, height=240)
    config = SampleConfig(point_labels="box")
    samples = [s for seed in range(2) for s in samples_from_frame(
        table_scene(camera, np.random.default_rng(seed), n_objects=4), config, np.random.default_rng(seed))]
    batch = collate(samples)
    out = BatchAugmenter(AugmentConfig(jitter=NO_JITTER))(batch, torch.Generator().manual_seed(0))
    assert set(out) == set(batch) and out["points"].dtype == torch.float32
    # Relabelled object points lie within the margin of the original box; the cage stretches that
    # margin by at most its largest scale (1.3), so they stay within 1.3 margins of the new box.
    obj = points_cam_to_obj(out["points"], out["rotation"], out["translation_m"])
    excess = (obj.abs() - out["size_m"][:, None] / 2).amax(-1)
    assert float(excess[out["seg"] == 1].max()) <= 1.3 * config.relabel_margin_m + 1e-5


def test_bad_batches_are_refused():
    augment = BatchAugmenter()
    batch = mixed_batch(0, per_category=1)
    with pytest.raises(ValueError, match="lacks keys"):
        augment({k: v for k, v in batch.items() if k != "size_m"}, torch.Generator())
    with pytest.raises(ValueError, match="points"):
        augment({**batch, "points": batch["points"].long()}, torch.Generator())


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_augmentation_on_cuda_keeps_exact_labels():
    batch = {k: v.cuda() for k, v in mixed_batch(11).items()}
    batch = {k: v.float() if v.is_floating_point() else v for k, v in batch.items()}
    augment = BatchAugmenter(AugmentConfig(deform=DeformConfig(probability=1.0), jitter=NO_JITTER))
    out = augment(batch, torch.Generator(device="cuda").manual_seed(0))
    assert out["points"].is_cuda and out["size_m"].is_cuda
    assert_tight_box(out["points"], out["seg"], out["rotation"], out["translation_m"], out["size_m"],
                     atol=1e-5)
    with pytest.raises(ValueError, match="generator"):
        augment(batch, torch.Generator())
