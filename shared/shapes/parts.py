"""Closed triangle-mesh parts and their assembly into one canonical-frame object shape.

CONVENTIONS
- A part is a closed (watertight), consistently wound triangle surface whose faces wind
  counter-clockwise seen from outside, so its signed volume is positive.
- Parts of one object may interpenetrate (a mug handle sunk into the wall, a lens barrel
  sunk into the camera body); they are concatenated, never unioned, so every connected
  component of the final mesh stays a closed part and no boolean engine is needed.
- Vertices are float64 metres, faces int64 indices into the part's own vertices.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import trimesh

from fsnet.shared.categories import Category
from fsnet.shared.shapes.base import ObjectShape


@dataclass(frozen=True)
class Part:
    """One closed surface: ``vertices`` (V, 3) float64 metres, ``faces`` (F, 3) int64."""

    vertices: np.ndarray
    faces: np.ndarray

    def transformed(self, rotation: np.ndarray | None = None, translation_m: np.ndarray | None = None) -> Part:
        """The part moved by ``p' = R @ p + t``; R must be proper (det +1) to keep the winding outward."""
        vertices = self.vertices
        if rotation is not None:
            vertices = vertices @ np.asarray(rotation, dtype=np.float64).T
        if translation_m is not None:
            vertices = vertices + np.asarray(translation_m, dtype=np.float64)
        return Part(vertices, self.faces)


def choose(rng: np.random.Generator, shares: dict[str, float]) -> str:
    """One name of ``shares`` (name -> share, any positive scale), drawn with probability proportional to its share."""
    names = tuple(shares)
    weights = np.array([shares[n] for n in names], dtype=np.float64)
    return names[int(rng.choice(len(names), p=weights / weights.sum()))]


def rotation_x(angle_rad: float) -> np.ndarray:
    """(3, 3) rotation about +X by ``angle_rad`` (right hand); +90 deg maps +Y onto +Z."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def assemble_shape(category: Category, mesh_id: str, parts: Sequence[Part],
                   handle_parts: Sequence[Part] = ()) -> ObjectShape:
    """Concatenate parts into one mesh re-centred on its tight box, and wrap it as an ObjectShape.

    Args:
        category: the category of the object.
        mesh_id: its stable identifier.
        parts: the closed parts of the object, in its canonical orientation, any origin.
        handle_parts: parts that form a mug handle; appended after ``parts`` and marked in
            ``handle_faces``. When empty, ``handle_faces`` is None.

    Returns:
        The shape with the tight box centre at the origin and ``size_m`` equal to its extents.
    """
    all_parts = [*parts, *handle_parts]
    offsets = np.cumsum([0] + [len(p.vertices) for p in all_parts[:-1]])
    vertices = np.concatenate([p.vertices for p in all_parts]).astype(np.float64)
    faces = np.concatenate([p.faces + off for p, off in zip(all_parts, offsets, strict=True)]).astype(np.int64)
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    vertices = vertices - (lo + hi) / 2.0
    # Recompute the extents from the shifted vertices so size_m is exactly what a reader measures.
    size_m = vertices.max(axis=0) - vertices.min(axis=0)
    handle_faces = None
    if handle_parts:
        n_handle = sum(len(p.faces) for p in handle_parts)
        handle_faces = np.zeros(len(faces), dtype=bool)
        handle_faces[len(faces) - n_handle:] = True
    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=False, validate=False)
    return ObjectShape(category=category, mesh_id=mesh_id, mesh=mesh, size_m=size_m, handle_faces=handle_faces)
