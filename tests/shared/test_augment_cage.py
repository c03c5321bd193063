"""Box-cage deformation: labels checked against the tight boxes of deformed shapes, for every category."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from fsnet.shared.augment import (
    DEFAULT_CAGE_RULES,
    CageDeformation,
    CageRule,
    DeformConfig,
    apply_cage_deformation,
    points_cam_to_obj,
    sample_cage_deformations,
)
from fsnet.shared.categories import CATEGORIES, category_index, mean_size_m
from fsnet.shared.geometry import random_rotations

ALWAYS = DeformConfig(probability=1.0)
#: Per category, a shape whose widest sections are where the rules assume (see cage_rules.py).
EXACT_SHAPE = {"bottle": "blob", "bowl": "bowl", "camera": "blob", "can": "cylinder", "laptop": "blob",
               "mug": "blob"}
ROUND = ("bottle", "bowl", "can", "mug")


def box_surface(k: int = 9) -> np.ndarray:
    """(6 k^2, 3) points on the surface of the unit box [-1/2, 1/2]^3, corners and edges included."""
    grid = np.linspace(-0.5, 0.5, k)
    a, b = (x.ravel() for x in np.meshgrid(grid, grid))
    faces = []
    for axis in range(3):
        for sign in (-0.5, 0.5):
            face = np.empty((k * k, 3))
            face[:, axis] = sign
            face[:, [i for i in range(3) if i != axis]] = np.stack([a, b], axis=1)
            faces.append(face)
    return np.concatenate(faces)


def unit_shape(kind: str, rng: np.random.Generator) -> np.ndarray:
    """Points of a shape whose tight box is exactly the unit box [-1/2, 1/2]^3.

    ``box``: its surface. ``blob``: random interior points plus one point on each face, so the extremes
    lie anywhere. ``cylinder``: a cylinder about Y (full width at both ends). ``bowl``: a frustum
    about Y widest at the top rim. Round shapes are 16-point rings, angle 0 on +X.
    """
    if kind == "box":
        return box_surface()
    if kind == "blob":
        extremes = rng.uniform(-0.5, 0.5, size=(6, 3))
        for face in range(6):
            extremes[face, face // 2] = 0.5 if face % 2 else -0.5
        return np.concatenate([rng.uniform(-0.5, 0.5, size=(400, 3)), extremes])
    angle, height = np.meshgrid(np.linspace(0, 2 * np.pi, 16, endpoint=False), np.linspace(0.0, 1.0, 21))
    radius = 0.5 * np.ones_like(height) if kind == "cylinder" else 0.25 + 0.25 * height
    return np.stack([radius * np.cos(angle), height - 0.5, radius * np.sin(angle)], axis=-1).reshape(-1, 3)


def posed_batch(category: str, unit_points: np.ndarray, batch: int, rng: np.random.Generator,
                n_background: int = 64) -> dict[str, torch.Tensor]:
    """A float64 batch of one category: ``unit_points`` at random sizes and poses, then background points."""
    size = mean_size_m(category) * rng.uniform(0.8, 1.2, size=(batch, 3))
    if category in ROUND:
        size[:, 2] = size[:, 0]  # circular sections need sx = sz
    rotation = random_rotations(batch, rng)
    translation = np.array([0.0, 0.0, 0.8]) + rng.uniform(-0.2, 0.2, size=(batch, 3))
    points = (unit_points[None] * size[:, None]) @ np.swapaxes(rotation, 1, 2) + translation[:, None]
    background = translation[:, None] + rng.uniform(-0.4, 0.4, size=(batch, n_background, 3))
    seg = np.concatenate([np.ones(points.shape[:2]), np.zeros((batch, n_background))], axis=1)
    return {"points": torch.from_numpy(np.concatenate([points, background], axis=1)),
            "seg": torch.from_numpy(seg.astype(np.int64)),
            "category": torch.full((batch,), category_index(category), dtype=torch.int64),
            "rotation": torch.from_numpy(rotation), "translation_m": torch.from_numpy(translation),
            "size_m": torch.from_numpy(size)}


def deform(batch: dict[str, torch.Tensor], seed: int, config: DeformConfig = ALWAYS):
    deformation = sample_cage_deformations(batch["category"], config, torch.Generator().manual_seed(seed),
                                           torch.float64)
    points, translation, size = apply_cage_deformation(batch["points"], batch["seg"], batch["rotation"],
                                                       batch["translation_m"], batch["size_m"], deformation)
    return deformation, points, translation, size


def assert_tight_box(points: torch.Tensor, seg: torch.Tensor, rotation: torch.Tensor,
                     translation: torch.Tensor, size: torch.Tensor, atol: float = 1e-9) -> None:
    """The object points' tight box in the label's object frame is exactly [-size/2, size/2]."""
    obj = points_cam_to_obj(points, rotation, translation)
    inf = torch.tensor(float("inf"), dtype=obj.dtype, device=obj.device)
    is_object = (seg == 1)[..., None]
    torch.testing.assert_close(torch.where(is_object, obj, -inf).amax(1), size / 2, atol=atol, rtol=0)
    torch.testing.assert_close(torch.where(is_object, obj, inf).amin(1), -size / 2, atol=atol, rtol=0)


@pytest.mark.parametrize("category", CATEGORIES)
def test_deformed_box_surface_has_the_labelled_tight_box(category):
    rng = np.random.default_rng(CATEGORIES.index(category))
    batch = posed_batch(category, box_surface(), 48, rng)
    _, points, translation, size = deform(batch, seed=CATEGORIES.index(category))
    assert_tight_box(points, batch["seg"], batch["rotation"], translation, size)
    background = batch["seg"] == 0
    assert torch.equal(points[background], batch["points"][background])
    rule = DEFAULT_CAGE_RULES[category]
    ratio = size / batch["size_m"]
    low = torch.tensor([r[0] for r in rule.scale_range]) - torch.tensor(rule.face_move).reshape(3, 2).sum(1)
    high = torch.tensor([r[1] for r in rule.scale_range]) + torch.tensor(rule.face_move).reshape(3, 2).sum(1)
    assert bool(((ratio >= low - 1e-12) & (ratio <= high + 1e-12)).all())
    assert bool(((ratio - 1).abs().amax(1) > 1e-3).all())  # every object really changed
    if rule.tie_xz:
        torch.testing.assert_close(ratio[:, 0], ratio[:, 2], atol=1e-12, rtol=0)
    else:
        assert bool(((ratio[:, 0] - ratio[:, 2]).abs() > 1e-3).any())


@pytest.mark.parametrize("category", CATEGORIES)
def test_labels_stay_exact_for_the_shapes_each_rule_assumes(category):
    rng = np.random.default_rng(10 + CATEGORIES.index(category))
    batch = posed_batch(category, unit_shape(EXACT_SHAPE[category], rng), 48, rng)
    deformation, points, translation, size = deform(batch, seed=10 + CATEGORIES.index(category))
    assert_tight_box(points, batch["seg"], batch["rotation"], translation, size)
    if any(DEFAULT_CAGE_RULES[category].taper_ends):
        assert bool((deformation.taper < 0.99).any())  # the taper was exercised


@pytest.mark.parametrize("category", ROUND)
def test_round_bodies_keep_circular_sections(category):
    rng = np.random.default_rng(20)
    ring = unit_shape("cylinder", rng) * [0.6, 1.0, 0.6] + [-0.15, 0.0, 0.1]  # an off-centre axis, as a mug's
    batch = posed_batch(category, ring, 32, rng, n_background=0)
    _, points, translation, _ = deform(batch, seed=21)
    obj = points_cam_to_obj(points, batch["rotation"], translation).reshape(32, 21, 16, 3)
    radius = (obj[..., [0, 2]] - obj[..., [0, 2]].mean(2, keepdim=True)).norm(dim=-1)
    torch.testing.assert_close(radius, radius.mean(2, keepdim=True).expand_as(radius), atol=1e-12, rtol=0)
    assert bool((obj[..., 1].std(2) < 1e-12).all())  # each ring stays level


def test_identity_deformation_changes_nothing():
    rng = np.random.default_rng(30)
    batch = posed_batch("laptop", box_surface(), 8, rng)
    identity = CageDeformation.identity(8, dtype=torch.float64)
    points, translation, size = apply_cage_deformation(batch["points"], batch["seg"], batch["rotation"],
                                                       batch["translation_m"], batch["size_m"], identity)
    torch.testing.assert_close(points, batch["points"], atol=1e-12, rtol=0)
    torch.testing.assert_close(translation, batch["translation_m"], atol=1e-15, rtol=0)
    torch.testing.assert_close(size, batch["size_m"], atol=1e-15, rtol=0)
    none = DeformConfig(probability=0.0)
    _, points, _, size = deform(batch, seed=0, config=none)
    torch.testing.assert_close(size, batch["size_m"], atol=1e-15, rtol=0)


def test_moving_one_face_moves_the_box_centre_and_the_translation_label():
    rng = np.random.default_rng(40)
    batch = posed_batch("camera", box_surface(), 1, rng)
    moved = CageDeformation.identity(1, dtype=torch.float64)
    moved = CageDeformation(low=moved.low, mid=moved.mid, high=moved.high + torch.tensor([[0.0, 0.0, 0.2]],
                            dtype=torch.float64), taper=moved.taper)  # the +Z face 20 % outward
    # The mid-plane stays at the old centre, so only the front half stretches: a longer lens.
    points, translation, size = apply_cage_deformation(batch["points"], batch["seg"], batch["rotation"],
                                                       batch["translation_m"], batch["size_m"], moved)
    s = batch["size_m"][0]
    torch.testing.assert_close(size[0], s * torch.tensor([1.0, 1.0, 1.2], dtype=torch.float64))
    centre_shift = torch.stack([s[0] * 0, s[1] * 0, 0.1 * s[2]])
    expected_t = batch["translation_m"][0] + batch["rotation"][0] @ centre_shift
    torch.testing.assert_close(translation[0], expected_t)
    assert_tight_box(points, batch["seg"], batch["rotation"], translation, size)


def test_sampling_is_deterministic_per_seed():
    category = torch.arange(6).repeat(4)
    a = sample_cage_deformations(category, ALWAYS, torch.Generator().manual_seed(5))
    b = sample_cage_deformations(category, ALWAYS, torch.Generator().manual_seed(5))
    c = sample_cage_deformations(category, ALWAYS, torch.Generator().manual_seed(6))
    assert torch.equal(a.low, b.low) and torch.equal(a.taper, b.taper)
    assert not torch.equal(a.low, c.low)


@pytest.mark.parametrize("kwargs, match", [
    ({"scale_range": ((0.8, 1.2), (1.2, 0.8), (0.8, 1.2))}, "scale_range"),
    ({"face_move": (0.5, 0.5, 0, 0, 0, 0)}, "collapse"),
    ({"mid_plane_move": (0.0, 0.5, 0.0)}, "mid_plane_move"),
    ({"taper_min": 0.0}, "taper_min"),
    ({"tie_xz": True, "face_move": (0.05, 0, 0, 0, 0, 0)}, "tie_xz"),
    ({"tie_xz": True, "scale_range": ((0.8, 1.2), (0.8, 1.2), (0.9, 1.1))}, "tie_xz"),
])
def test_implausible_or_inexact_rules_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        CageRule(**kwargs)


def test_config_needs_a_rule_for_every_category():
    with pytest.raises(ValueError, match="lack categories"):
        DeformConfig(rules={"mug": CageRule()})
    with pytest.raises(ValueError, match="probability"):
        DeformConfig(probability=1.5)
