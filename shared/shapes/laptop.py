"""Procedural laptops: a wedge-shaped base, a lid opened about a hinge at the back, a hinge barrel.

CONVENTIONS
- Canonical laptop frame (docs/conventions.md): the base lies in the X-Z plane at the
  bottom, its hinge edge parallel to X at the back (-Z), its front edge at +Z; the lid
  rises from the hinge. Metres. Built with the base's bottom at y = 0 and its footprint
  centred on the Y axis, then re-centred by shared/shapes/parts.py.
- The opening angle is measured at the hinge from the base's top (toward +Z, the front)
  to the lid: 90 deg is upright, more leans the lid back over -Z.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fsnet.shared.shapes.parts import Part
from fsnet.shared.shapes.solids import counter_clockwise, extrude_convex, regular_polygon, rounded_polygon

HINGE_SIDES = 16


@dataclass(frozen=True)
class LaptopParams:
    """Shape of a laptop, metres and radians.

    Attributes:
        width_m: along X (base and lid).
        depth_m: of the base, along Z.
        back_thickness_m / front_thickness_m: of the base at the hinge and at the front.
        edge_radius_m: rounding of the base's edges seen from the side.
        lid_length_m / lid_thickness_m: of the lid (screen).
        opening_rad: hinge angle between the base top and the lid.
        hinge_radius_m: radius of the hinge barrel along the back edge, 0 for none;
            hinge_length_m its length.
    """

    width_m: float
    depth_m: float
    back_thickness_m: float
    front_thickness_m: float
    edge_radius_m: float
    lid_length_m: float
    lid_thickness_m: float
    opening_rad: float
    hinge_radius_m: float
    hinge_length_m: float


def sample_laptop_params(rng: np.random.Generator) -> LaptopParams:
    """Draw a laptop: 28-40 cm wide, 62-78 % as deep, opened 70-130 deg."""
    width = rng.uniform(0.28, 0.40)
    depth = width * rng.uniform(0.62, 0.78)
    back = rng.uniform(0.012, 0.026)
    has_hinge = rng.random() < 0.5
    return LaptopParams(
        width_m=width,
        depth_m=depth,
        back_thickness_m=back,
        front_thickness_m=back * rng.uniform(0.55, 1.0),
        edge_radius_m=back * rng.uniform(0.05, 0.25),
        lid_length_m=depth * rng.uniform(0.92, 1.0),
        # At most half the base, so a lid leaning far back still ends inside the base.
        lid_thickness_m=rng.uniform(0.004, min(0.01, 0.5 * back)),
        opening_rad=np.deg2rad(rng.uniform(70.0, 130.0)),
        hinge_radius_m=back * rng.uniform(0.3, 0.45) if has_hinge else 0.0,
        hinge_length_m=width * rng.uniform(0.5, 0.9),
    )


def laptop_parts(p: LaptopParams) -> list[Part]:
    """Base, lid and (optional) hinge barrel, each a closed prism along X."""
    half_w, half_d = p.width_m / 2.0, p.depth_m / 2.0
    # Side profiles are drawn in the (y, z) plane, the plane of a prism along X.
    base = np.array([[0.0, -half_d], [0.0, half_d], [p.front_thickness_m, half_d], [p.back_thickness_m, -half_d]])
    base = rounded_polygon(counter_clockwise(base), min(p.edge_radius_m, 0.45 * p.front_thickness_m))
    parts = [extrude_convex(base, -half_w, half_w, "x")]

    t = p.lid_thickness_m
    along = np.array([np.sin(p.opening_rad), np.cos(p.opening_rad)])
    outward = np.array([np.cos(p.opening_rad), -np.sin(p.opening_rad)])
    # The lid's lower edge is sunk half its thickness into the base so no crack shows at
    # the hinge; upright, its back is flush with the back of the base.
    hinge = np.array([p.back_thickness_m - t / 2.0, -half_d + t])
    lid = np.array([hinge, hinge + outward * t, hinge + outward * t + along * p.lid_length_m,
                    hinge + along * p.lid_length_m])
    lid = rounded_polygon(counter_clockwise(lid), 0.4 * t, arc_points=3)
    parts.append(extrude_convex(lid, -half_w, half_w, "x"))

    if p.hinge_radius_m > 0.0:
        centre = (p.back_thickness_m, -half_d + p.hinge_radius_m)
        barrel = regular_polygon(p.hinge_radius_m, HINGE_SIDES, centre)
        parts.append(extrude_convex(barrel, -p.hinge_length_m / 2.0, p.hinge_length_m / 2.0, "x"))
    return parts
