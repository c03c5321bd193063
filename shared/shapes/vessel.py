"""Open thin-walled vessels (bowls, mug bodies) as solids of revolution.

CONVENTIONS
- Metres, +Y up, the vessel's axis is the Y axis, its foot (or bottom) at y = 0.
- The outside of the wall is a superellipse quadrant joined to a flat bottom; the inside is
  the same quadrant with shorter semi-axes about the same centre, so it nests strictly
  inside the outside for every parameter value. Both are then scaled radially by the same
  height-dependent factor (flare or taper), which keeps the nesting: the wall can never
  cross itself.
- The profile follows shared/shapes/revolve.py: axis -> outside -> rim -> inside -> axis.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from fsnet.shared.shapes.revolve import arc


@dataclass(frozen=True)
class VesselParams:
    """Shape of an open vessel.

    Attributes:
        rim_radius_m: outer radius at the rim, after flare.
        wall_height_m: height of the wall from the outer bottom to the rim (foot excluded).
        base_fraction: flat part of the bottom as a fraction of the (unflared) rim radius.
        exponent: superellipse exponent of the wall; 2 is a round bowl, large is a cylinder
            with a tight bottom corner, toward 1 a cone.
        flare: radial scale at the rim relative to the bottom, minus one (< 0 narrows upward).
        flare_power: how the scale grows with height, ``1 + flare * (y / H) ** flare_power``.
        wall_m: wall thickness at the rim (before flare).
        bottom_m: thickness of the bottom.
        rim: "round" (a half-round bead) or "flat".
        foot_height_m: height of a foot ring under the bottom, 0 for none.
        foot_outer_radius_m / foot_width_m: the foot ring's outer radius and width.
    """

    rim_radius_m: float
    wall_height_m: float
    base_fraction: float
    exponent: float
    flare: float
    flare_power: float
    wall_m: float
    bottom_m: float
    rim: Literal["round", "flat"]
    foot_height_m: float = 0.0
    foot_outer_radius_m: float = 0.0
    foot_width_m: float = 0.0


@dataclass(frozen=True)
class VesselProfile:
    """A vessel's revolution profile and its two wall curves (all (P, 2) (r, y) metres).

    ``outer_wall`` and ``inner_wall`` run bottom to top with y increasing, for fitting
    attachments such as a mug handle.
    """

    profile_ry: np.ndarray
    outer_wall: np.ndarray
    inner_wall: np.ndarray


def vessel_profile(p: VesselParams, wall_points: int = 14) -> VesselProfile:
    """The closed revolution profile of the thin-walled vessel ``p``."""
    h = p.wall_height_m
    core_radius = p.rim_radius_m / (1.0 + p.flare)
    base = p.base_fraction * core_radius
    semi_r = core_radius - base
    outer = _superellipse_wall(base, semi_r, h, h, p.exponent, wall_points)
    inner = _superellipse_wall(base, semi_r - p.wall_m, h, h - p.bottom_m, p.exponent, wall_points)
    outer = _flared(np.concatenate([[[0.0, 0.0]], outer]), p)
    inner = _flared(np.concatenate([[[0.0, p.bottom_m]], inner]), p)

    r_out, r_in = outer[-1, 0], inner[-1, 0]
    if p.rim == "round":
        rim = arc(((r_out + r_in) / 2.0, h), (r_out - r_in) / 2.0, 0.0, np.pi, 7)[1:-1]
    else:
        rim = np.empty((0, 2))

    lift = p.foot_height_m
    underside = outer
    if lift > 0.0:
        r_fo, r_fi = p.foot_outer_radius_m, p.foot_outer_radius_m - p.foot_width_m
        # A slight bevel on both sides of the ring, as on thrown pottery.
        bevel = 0.25 * min(p.foot_width_m, lift)
        foot = np.array([[0.0, 0.0], [r_fi, 0.0], [r_fi + bevel, -lift], [r_fo - bevel, -lift], [r_fo, 0.0]])
        underside = np.concatenate([foot, outer[outer[:, 0] > r_fo]])
    profile = np.concatenate([underside, rim, inner[::-1]]) + [0.0, lift]
    return VesselProfile(profile, outer + [0.0, lift], inner + [0.0, lift])


def _superellipse_wall(base_m: float, semi_r_m: float, top_y_m: float, semi_y_m: float, exponent: float,
                       points: int) -> np.ndarray:
    """(points, 2) quadrant centred at (base, top) from the bottom (base, top - semi_y) to the rim."""
    phi = np.linspace(0.0, np.pi / 2.0, points)
    e = 2.0 / exponent
    r = base_m + semi_r_m * np.sin(phi) ** e
    y = top_y_m - semi_y_m * np.cos(phi) ** e
    return np.stack([r, y], axis=1)


def _flared(curve_ry: np.ndarray, p: VesselParams) -> np.ndarray:
    t = np.clip(curve_ry[:, 1] / p.wall_height_m, 0.0, 1.0)
    scale = 1.0 + p.flare * t**p.flare_power
    return np.stack([curve_ry[:, 0] * scale, curve_ry[:, 1]], axis=1)
