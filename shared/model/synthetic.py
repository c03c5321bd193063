"""Synthetic object crops with exact labels: the visible faces of a box at a known pose, plus background.

For tests and benchmarks of the model, not a training data path: it has no sensor model and no
real shapes. Every label is exact by construction: ``seg`` marks the box points, ``rotation`` /
``translation_m`` / ``size_m`` are the box's pose and extents.

CONVENTIONS
- Camera frame (OpenCV: x right, y down, z forward), metres; poses are R_cam_from_obj.
- The box is centred on the object origin with extents ``size_m`` along object X, Y, Z. A face is
  visible when its outward normal points toward the camera; visible faces are sampled uniformly by
  area (no occlusion between faces is needed for a convex box seen from outside).
- Background: a support plane under the object (camera-frame "floor" through the box's lowest
  corner) and uniform clutter in a window around the object, together ``1 - object_fraction``.
"""

from __future__ import annotations

import numpy as np
import torch

from fsnet.shared.categories import CATEGORIES, MEAN_SIZE_M, SYMMETRIC_ABOUT_Y
from fsnet.shared.geometry.rotations import random_rotations

# Outward normals of the six faces in the object frame (+X, -X, +Y, -Y, +Z, -Z).
_NORMALS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float64)


def upright_rotations(n: int, rng: np.random.Generator) -> np.ndarray:
    """Poses of objects standing on a table seen from above: (n, 3, 3).

    ``Rx(elevation) @ diag(1, -1, -1) @ Ry(yaw)``: the object turns freely about its own Y axis, stands
    upright (object +Y = camera -y), and the camera looks down on it by 10-60 degrees (object +Y leans
    toward the camera).
    """
    yaw = np.radians(rng.uniform(-180.0, 180.0, n))
    elevation = np.radians(rng.uniform(10.0, 60.0, n))
    c, s = np.cos(elevation), np.sin(elevation)
    z, o = np.zeros(n), np.ones(n)
    rx = np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2)
    c, s = np.cos(yaw), np.sin(yaw)
    ry = np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2)
    return rx @ np.diag([1.0, -1.0, -1.0]) @ ry


def _box_points(size: np.ndarray, rotation: np.ndarray, translation: np.ndarray, n: int,
                rng: np.random.Generator) -> np.ndarray:
    """(n, 3) camera-frame points on the camera-facing faces of one box."""
    half = size / 2.0
    centres_obj = _NORMALS * half  # face centres
    normals_cam = _NORMALS @ rotation.T
    centres_cam = centres_obj @ rotation.T + translation
    visible = np.einsum("fi,fi->f", normals_cam, centres_cam) < 0
    axes = np.abs(_NORMALS).argmax(1)
    areas = np.array([np.prod(np.delete(size, a)) for a in axes]) * visible
    face = rng.choice(6, size=n, p=areas / areas.sum())
    pts = rng.uniform(-1.0, 1.0, (n, 3)) * half
    pts[np.arange(n), axes[face]] = (_NORMALS[face] * half).sum(1)
    return pts @ rotation.T + translation


def synthetic_batch(n_points: int, batch_size: int, seed: int = 0, categories: tuple[str, ...] = CATEGORIES,
                    object_fraction: float = 0.6, upright: bool = True) -> dict[str, torch.Tensor]:
    """A batch in the model's input contract, with exact labels.

    Args:
        n_points: N points per crop.
        batch_size: B crops; categories cycle through ``categories`` (indices into CATEGORIES).
        seed: everything is drawn from ``numpy.random.default_rng(seed)``.
        object_fraction: share of the N points on the box.
        upright: table-top poses (:func:`upright_rotations`) or rotations uniform on SO(3).
    Returns:
        ``points`` (B, N, 3) float32, ``category`` (B,) int64, ``seg`` (B, N) int64, ``rotation`` (B, 3, 3),
        ``translation_m`` (B, 3), ``size_m`` (B, 3) float32, ``symmetric`` (B,) bool.
    """
    rng = np.random.default_rng(seed)
    names = [categories[i % len(categories)] for i in range(batch_size)]
    rotations = upright_rotations(batch_size, rng) if upright else random_rotations(batch_size, rng)
    sizes = np.array([MEAN_SIZE_M[c] for c in names]) * rng.uniform(0.8, 1.2, (batch_size, 3))
    translations = np.stack([rng.uniform(-0.15, 0.15, batch_size), rng.uniform(-0.1, 0.1, batch_size),
                             rng.uniform(0.5, 1.1, batch_size)], -1)
    n_obj = int(round(n_points * object_fraction))
    points = np.empty((batch_size, n_points, 3))
    seg = np.zeros((batch_size, n_points), dtype=np.int64)
    for b in range(batch_size):
        obj = _box_points(sizes[b], rotations[b], translations[b], n_obj, rng)
        radius = 0.6 * np.linalg.norm(sizes[b])
        n_bg = n_points - n_obj
        n_plane = n_bg // 2
        floor_y = obj[:, 1].max()  # camera y points down: the lowest visible point
        plane = translations[b] + np.stack([rng.uniform(-radius, radius, n_plane), np.zeros(n_plane),
                                            rng.uniform(-radius, radius, n_plane)], -1)
        plane[:, 1] = floor_y + 0.005
        clutter = translations[b] + rng.uniform(-radius, radius, (n_bg - n_plane, 3))
        pts = np.concatenate([obj, plane, clutter])
        labels = np.concatenate([np.ones(n_obj, dtype=np.int64), np.zeros(n_bg, dtype=np.int64)])
        order = rng.permutation(n_points)
        points[b], seg[b] = pts[order], labels[order]
    return {
        "points": torch.from_numpy(points).float(),
        "category": torch.tensor([CATEGORIES.index(c) for c in names], dtype=torch.int64),
        "seg": torch.from_numpy(seg),
        "rotation": torch.from_numpy(rotations).float(),
        "translation_m": torch.from_numpy(translations).float(),
        "size_m": torch.from_numpy(sizes).float(),
        "symmetric": torch.tensor([c in SYMMETRIC_ABOUT_Y for c in names]),
    }
