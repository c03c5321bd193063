"""What every object shape is, whether procedural or loaded from a user's mesh file.

CONVENTIONS
- Meshes are in the canonical object frame of their category (docs/conventions.md): metres,
  origin at the centre of the tight axis-aligned bounding box, +Y up.
- Faces wind counter-clockwise seen from outside (outward normals), consistently, so that
  renderers that cull back faces show no holes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from fsnet.shared.categories import Category


@dataclass(frozen=True, eq=False)
class ObjectShape:
    """One object instance: its mesh in the canonical frame and the facts labels need.

    Attributes:
        category: one of fsnet.shared.categories.CATEGORIES.
        mesh_id: stable identifier, ``procedural/<category>/<seed:06d>`` or ``user/<category>/<file stem>``.
        mesh: the triangle mesh, canonical frame, metres.
        size_m: (3,) float64 tight box extents (x, y, z) of ``mesh`` in metres.
        handle_faces: for mugs, (F,) bool marking the faces of the handle (for handle
            visibility); None for other categories or when unknown.
    """

    category: Category
    mesh_id: str
    mesh: trimesh.Trimesh
    size_m: np.ndarray
    handle_faces: np.ndarray | None = None
