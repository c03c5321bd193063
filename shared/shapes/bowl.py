"""Procedural bowls: open thin-walled solids of revolution with an optional foot ring.

CONVENTIONS
- Canonical bowl frame (docs/conventions.md): axis = Y, opening toward +Y, metres. The
  parts are built with the foot at y = 0 and re-centred by shared/shapes/parts.py.
"""

from __future__ import annotations

import numpy as np

from fsnet.shared.shapes.parts import Part
from fsnet.shared.shapes.revolve import revolve_profile
from fsnet.shared.shapes.vessel import VesselParams, vessel_profile

SEGMENTS = 48


def sample_bowl_params(rng: np.random.Generator) -> VesselParams:
    """Draw a bowl: rim diameter 10-24 cm, height 28-60 % of it, round to near-conical walls."""
    rim_radius = rng.uniform(0.05, 0.12)
    height = 2.0 * rim_radius * rng.uniform(0.28, 0.6)
    base_fraction = rng.uniform(0.15, 0.55)
    wall = rng.uniform(0.003, 0.008)
    flare = rng.uniform(0.0, 0.35)
    core = rim_radius / (1.0 + flare)
    has_foot = rng.random() < 0.6
    foot_outer = core * base_fraction * rng.uniform(0.7, 0.95)
    return VesselParams(
        rim_radius_m=rim_radius,
        wall_height_m=height,
        base_fraction=base_fraction,
        exponent=rng.uniform(1.6, 3.5),
        flare=flare,
        flare_power=rng.uniform(1.5, 3.0),
        wall_m=wall,
        bottom_m=wall * rng.uniform(1.0, 1.6),
        rim="round" if rng.random() < 0.7 else "flat",
        foot_height_m=rim_radius * rng.uniform(0.05, 0.1) if has_foot else 0.0,
        foot_outer_radius_m=foot_outer,
        foot_width_m=min(rng.uniform(0.003, 0.008), 0.5 * foot_outer),
    )


def bowl_parts(p: VesselParams) -> list[Part]:
    """The bowl as one closed part."""
    return [revolve_profile(vessel_profile(p).profile_ry, SEGMENTS)]
