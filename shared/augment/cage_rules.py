"""Per-category rules of the box-cage deformation: what may change, by how much, and why it stays exact.

CONVENTIONS
- :data:`CAGE_RULES` is the registry: :func:`register_cage_rule` gives a category its default rule
  (docs/shapes.md, "Adding a category"); the deformation refuses a category without one.
- Canonical object frames (docs/conventions.md): +Y up; bottle, bowl and can are surfaces of
  revolution about Y; a mug's body axis is parallel to Y with the handle toward +X; laptop hinge
  along X at the back (-Z); camera lens toward +Z.
- Face order (-X, +X, -Y, +Y, -Z, +Z); axis order (x, y, z). Moves are fractions of the object's
  ORIGINAL extent along that axis; a positive face move is outward.
- Taper ends (bottom -Y, top +Y): an end face may shrink in area (its x and z width scaled by a
  factor in [taper_min, 1]). Only one end shrinks per sample and the other keeps its width, so the
  tight box is unchanged exactly when the object's widest section lies at the kept end. That holds
  for a bowl (widest at the rim, top: only the bottom may shrink) and a can (full width at both
  ends). It does not hold for a bottle (widest in the body) or a mug (the handle is mid-height),
  which therefore get no taper.

The rules keep every category plausible: surfaces of revolution (bottle, bowl, can) and the mug body
keep x = z scaling and no x/z face or mid-plane moves, so a circle stays a circle; a laptop and a
camera may change each side on its own.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

import torch

from fsnet.shared.categories import CATEGORY_SPECS, check_category
from fsnet.shared.config import Config, bounded

Range = tuple[float, float]


@dataclass(frozen=True)
class CageRule(Config):
    """The deformation ranges of one category.

    Attributes:
        scale_range: per axis (x, y, z) the (low, high) of the uniform extent scale factor.
        tie_xz: z uses the x scale (surfaces of revolution about Y, mug bodies).
        face_move: per face (-X, +X, -Y, +Y, -Z, +Z) the largest move, uniform in [-m, m], as a
            fraction of the original extent along the face normal.
        mid_plane_move: per axis the largest move of the cage's middle plane, as a fraction of the
            new extent (the halves on either side stretch differently: a longer neck, a deeper lens).
        taper_ends: (bottom, top): which end faces may shrink in area.
        taper_min: smallest width factor of a shrunk end face.
    """

    scale_range: tuple[Range, Range, Range] = ((0.8, 1.2), (0.8, 1.2), (0.8, 1.2))
    tie_xz: bool = False
    face_move: tuple[float, float, float, float, float, float] = bounded((0.0,) * 6, ge=0)
    mid_plane_move: tuple[float, float, float] = bounded((0.0, 0.0, 0.0), ge=0, lt=0.5)
    taper_ends: tuple[bool, bool] = (False, False)
    taper_min: float = bounded(1.0, gt=0, le=1)

    def __post_init__(self) -> None:
        super().__post_init__()
        for axis, (low, high) in zip("xyz", self.scale_range, strict=True):
            if not 0 < low <= high:
                raise ValueError(f"CageRule.scale_range[{axis}] must satisfy 0 < low <= high, "
                                 f"got {(low, high)}")
        for axis in range(3):
            # Both faces of an axis moving inward by their maximum must leave a positive extent.
            if self.face_move[2 * axis] + self.face_move[2 * axis + 1] >= self.scale_range[axis][0]:
                raise ValueError(f"CageRule.face_move on axis {'xyz'[axis]} could collapse the box: "
                                 f"{self.face_move[2 * axis:2 * axis + 2]} vs scale {self.scale_range[axis]}")
        moves_x_or_z = any(self.face_move[i] for i in (0, 1, 4, 5)) or self.mid_plane_move[0] \
            or self.mid_plane_move[2]
        if self.tie_xz and (self.scale_range[0] != self.scale_range[2] or moves_x_or_z):
            raise ValueError("CageRule.tie_xz needs equal x and z scale ranges and no x/z face or "
                             "mid-plane moves")


_Y_FACES = (0.0, 0.0, 0.05, 0.05, 0.0, 0.0)

#: The registry, category name -> rule: FS-Net's U(0.8, 1.2) extent scaling for every category,
#: plus the moves the category's shape family allows (see the module docstring).
CAGE_RULES: dict[str, CageRule] = {}

#: The registry, read only: the rules a DeformConfig uses unless it is given its own.
DEFAULT_CAGE_RULES: Mapping[str, CageRule] = MappingProxyType(CAGE_RULES)


def register_cage_rule(category: str, rule: CageRule) -> CageRule:
    """Make ``rule`` the default cage rule of ``category`` (a registered category)."""
    name = check_category(category)
    if name in CAGE_RULES:
        raise ValueError(f"category {name!r} already has a cage rule")
    CAGE_RULES[name] = rule
    return rule


register_cage_rule("bottle", CageRule(tie_xz=True, face_move=_Y_FACES, mid_plane_move=(0.0, 0.15, 0.0)))
register_cage_rule("bowl", CageRule(tie_xz=True, face_move=_Y_FACES, mid_plane_move=(0.0, 0.1, 0.0),
                                    taper_ends=(True, False), taper_min=0.7))
register_cage_rule("camera", CageRule(scale_range=((0.85, 1.15),) * 3, face_move=(0.05,) * 6,
                                      mid_plane_move=(0.0, 0.0, 0.1)))
register_cage_rule("can", CageRule(tie_xz=True, face_move=_Y_FACES, mid_plane_move=(0.0, 0.1, 0.0),
                                   taper_ends=(True, True), taper_min=0.85))
register_cage_rule("laptop", CageRule(face_move=(0.05,) * 6, mid_plane_move=(0.0, 0.1, 0.0)))
register_cage_rule("mug", CageRule(tie_xz=True, face_move=_Y_FACES, mid_plane_move=(0.0, 0.1, 0.0)))


@dataclass(frozen=True)
class CageRuleTables:
    """The rules of every registered category as tensors indexed by category index (C rows)."""

    scale_low: torch.Tensor  # (C, 3)
    scale_high: torch.Tensor  # (C, 3)
    tie_xz: torch.Tensor  # (C,) bool
    face_move: torch.Tensor  # (C, 6)
    mid_plane_move: torch.Tensor  # (C, 3)
    taper_ends: torch.Tensor  # (C, 2) bool
    taper_min: torch.Tensor  # (C,)


def missing_rules(rules: Mapping[str, CageRule]) -> list[str]:
    """The registered categories ``rules`` has no rule for."""
    return [c for c in CATEGORY_SPECS if c not in rules]


def rule_tables(rules: Mapping[str, CageRule], device: torch.device, dtype: torch.dtype) -> CageRuleTables:
    """Tensors of the rules, rows in category index order (``fsnet.shared.categories.CATEGORY_SPECS``)."""
    missing = missing_rules(rules)
    if missing:
        raise ValueError(f"cage rules lack categories {missing}")
    ordered = [rules[c] for c in CATEGORY_SPECS]

    def table(values: list, kind: torch.dtype = dtype) -> torch.Tensor:
        return torch.tensor(values, dtype=kind, device=device)

    return CageRuleTables(
        scale_low=table([[r[0] for r in rule.scale_range] for rule in ordered]),
        scale_high=table([[r[1] for r in rule.scale_range] for rule in ordered]),
        tie_xz=table([rule.tie_xz for rule in ordered], torch.bool),
        face_move=table([list(rule.face_move) for rule in ordered]),
        mid_plane_move=table([list(rule.mid_plane_move) for rule in ordered]),
        taper_ends=table([list(rule.taper_ends) for rule in ordered], torch.bool),
        taper_min=table([rule.taper_min for rule in ordered]),
    )
