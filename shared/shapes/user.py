"""Shapes from the user's own mesh files: ``DIR/<category>/*.{obj,ply,glb,gltf,stl}``.

CONVENTIONS
- A user mesh is assumed to be in its category's canonical orientation already
  (docs/conventions.md: +Y up; mug handle toward +X; laptop hinge at -Z; camera lens
  toward +Z). The loader does not rotate it; it only scales it to metres and moves its
  tight box centre to the origin.
- Units: "m", "cm", "mm", or "auto": the unit whose scaled box diagonal is closest, by
  ratio, to the diagonal of the category's mean size (shared/categories.py); auto fails
  when even that unit leaves the diagonal more than ``AUTO_UNITS_MAX_RATIO`` times off.
- A scene (glTF, multi-object OBJ) is flattened into one mesh with its node transforms applied.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Literal

import numpy as np
import trimesh

from fsnet.shared.categories import CATEGORIES, UnknownCategoryError, check_category, mean_size_m
from fsnet.shared.shapes.base import ObjectShape

Units = Literal["m", "cm", "mm", "auto"]

MESH_SUFFIXES: frozenset[str] = frozenset({".obj", ".ply", ".glb", ".gltf", ".stl"})
#: Files that may sit next to meshes (materials, textures, glTF buffers) and are not meshes themselves.
COMPANION_SUFFIXES: frozenset[str] = frozenset({".mtl", ".png", ".jpg", ".jpeg", ".bmp", ".tga", ".webp", ".bin"})
METRES_PER_UNIT: dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001}
#: In auto mode, the largest accepted ratio between a mesh's diagonal and the category mean diagonal.
AUTO_UNITS_MAX_RATIO = 4.0


class UserMeshError(ValueError):
    """A user mesh folder or file that cannot be used; the message names the path."""


def load_user_shapes(directory: Path, units: Units, categories: Sequence[str]) -> dict[str, list[ObjectShape]]:
    """Load every mesh of ``directory/<category>/`` for the requested categories.

    Args:
        directory: the root folder; each sub-folder is named after a category.
        units: the length unit of the files, or "auto" to infer it per file.
        categories: the categories to load; each needs a non-empty sub-folder. Sub-folders
            of other known categories are skipped; a sub-folder named after no category
            is an error (a typo would otherwise silently drop its meshes).

    Returns:
        category -> shapes in file-name order, mesh_id ``user/<category>/<file stem>``.

    Raises:
        UserMeshError: missing directory, unknown category folder, missing or empty
            category folder, a file that is not a mesh or cannot be read, an empty mesh,
            units that cannot be inferred, two files with the same stem.
    """
    root = Path(directory)
    if units not in (*METRES_PER_UNIT, "auto"):
        raise UserMeshError(f"unknown mesh units {units!r}; expected one of m, cm, mm, auto")
    if not root.is_dir():
        raise UserMeshError(f"mesh directory {root} does not exist or is not a directory")
    for folder in sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")):
        if folder.name not in CATEGORIES:
            raise UserMeshError(f"mesh folder {folder} is not named after a category; "
                                f"expected one of {', '.join(CATEGORIES)}")
    shapes: dict[str, list[ObjectShape]] = {}
    for category in categories:
        try:
            name = check_category(category)
        except UnknownCategoryError as err:
            raise UserMeshError(str(err)) from err
        shapes[name] = _load_category(root / name, name, units)
    return shapes


def _load_category(folder: Path, category: str, units: Units) -> list[ObjectShape]:
    if not folder.is_dir():
        raise UserMeshError(f"no mesh folder {folder} for category {category!r}; add meshes there "
                            "or leave the category out")
    mesh_files = []
    for path in sorted(p for p in folder.iterdir() if p.is_file() and not p.name.startswith(".")):
        suffix = path.suffix.lower()
        if suffix in MESH_SUFFIXES:
            mesh_files.append(path)
        elif suffix not in COMPANION_SUFFIXES:
            raise UserMeshError(f"{path} is not a mesh file; expected one of "
                                f"{', '.join(sorted(MESH_SUFFIXES))}")
    if not mesh_files:
        raise UserMeshError(f"mesh folder {folder} holds no mesh files ({', '.join(sorted(MESH_SUFFIXES))})")
    stems: dict[str, Path] = {}
    for path in mesh_files:
        if path.stem in stems:
            raise UserMeshError(f"{path} and {stems[path.stem]} share the name {path.stem!r}; "
                                "mesh ids must be unique")
        stems[path.stem] = path
    return [load_user_shape(path, category, units) for path in mesh_files]


def load_user_shape(path: Path, category: str, units: Units) -> ObjectShape:
    """Load one mesh file as an ObjectShape of ``category`` (see the module CONVENTIONS)."""
    mesh = _read_mesh(path)
    scale = _metres_per_unit(mesh, path, category, units)
    mesh.apply_scale(scale)
    mesh.apply_translation(-mesh.bounds.mean(axis=0))
    if mesh.is_watertight and mesh.volume < 0.0:
        # A closed mesh wound inside out would be culled away by the renderer.
        mesh.invert()
    return ObjectShape(category=check_category(category), mesh_id=f"user/{category}/{path.stem}", mesh=mesh,
                       size_m=np.asarray(mesh.extents, dtype=np.float64).copy())


def _read_mesh(path: Path) -> trimesh.Trimesh:
    try:
        mesh = trimesh.load(path, force="mesh")
    except Exception as err:  # trimesh raises many types for broken files; all mean "unreadable"
        raise UserMeshError(f"cannot read mesh file {path}: {err}") from err
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise UserMeshError(f"mesh file {path} holds no triangles (empty, or not a mesh)")
    mesh.remove_unreferenced_vertices()
    if not np.all(np.isfinite(mesh.vertices)):
        raise UserMeshError(f"mesh file {path} has non-finite vertex coordinates")
    if not np.any(mesh.extents > 0.0):
        raise UserMeshError(f"mesh file {path} has no extent (all vertices coincide)")
    return mesh


def _metres_per_unit(mesh: trimesh.Trimesh, path: Path, category: str, units: Units) -> float:
    if units != "auto":
        return METRES_PER_UNIT[units]
    diagonal = float(np.linalg.norm(mesh.extents))
    target_m = float(np.linalg.norm(mean_size_m(category)))
    ratios = {unit: diagonal * scale / target_m for unit, scale in METRES_PER_UNIT.items()}
    unit = min(ratios, key=lambda u: abs(np.log(ratios[u])))
    if not 1.0 / AUTO_UNITS_MAX_RATIO <= ratios[unit] <= AUTO_UNITS_MAX_RATIO:
        raise UserMeshError(
            f"cannot infer the units of {path}: its box diagonal is {diagonal:.4g} file units, and no unit "
            f"(m, cm, mm) brings it within {AUTO_UNITS_MAX_RATIO:g}x of the mean {category} diagonal "
            f"{target_m:.3f} m; give the units explicitly (--mesh-units)")
    return METRES_PER_UNIT[unit]
