"""Procedural cans: closed solids of revolution, beverage (necked, domed) or food (rimmed, ribbed).

CONVENTIONS
- Canonical can frame (docs/conventions.md): axis = Y, top toward +Y, metres. Built with the
  bottom at y = 0 and re-centred by shared/shapes/parts.py.
- A can is closed, so the mesh is one watertight part; its lids sit recessed inside the rims.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from fsnet.shared.shapes.parts import Part
from fsnet.shared.shapes.revolve import revolve_profile, smooth_step

SEGMENTS = 40


@dataclass(frozen=True)
class CanParams:
    """Shape of a can, metres.

    Attributes:
        style: "beverage" (tapered neck and base, domed bottom) or "food" (straight body,
            rolled rims at both ends, optional ribs).
        radius_m: body radius.
        height_m: total height.
        neck_radius_m / neck_height_m: beverage only: radius at the top rim and height of
            the taper up to it; the base tapers to ``base_radius_m`` over ``base_height_m``.
        rim_m: how far a rim stands out (food) or up (beverage) and its bead size.
        lid_recess_m: depth of the lid below the rim (both ends for food cans).
        ribs: number of ribs rolled into a food can's body (0 for none); rib_depth_m their depth.
    """

    style: Literal["beverage", "food"]
    radius_m: float
    height_m: float
    neck_radius_m: float
    neck_height_m: float
    base_radius_m: float
    base_height_m: float
    rim_m: float
    lid_recess_m: float
    ribs: int
    rib_depth_m: float


def sample_can_params(rng: np.random.Generator) -> CanParams:
    """Draw a can: beverage cans 5.2-7 cm across and 1.6-2.8 x as tall, food cans 6-10.5 cm, squatter."""
    if rng.random() < 0.6:
        radius = rng.uniform(0.026, 0.035)
        return CanParams(
            style="beverage",
            radius_m=radius,
            height_m=float(np.clip(2.0 * radius * rng.uniform(1.6, 2.8), 0.09, 0.20)),
            neck_radius_m=radius * rng.uniform(0.8, 0.9),
            neck_height_m=rng.uniform(0.008, 0.018),
            base_radius_m=radius * rng.uniform(0.72, 0.85),
            base_height_m=rng.uniform(0.004, 0.01),
            rim_m=rng.uniform(0.0015, 0.0025),
            lid_recess_m=rng.uniform(0.003, 0.006),
            ribs=0,
            rib_depth_m=0.0,
        )
    radius = rng.uniform(0.03, 0.0525)
    return CanParams(
        style="food",
        radius_m=radius,
        height_m=float(np.clip(2.0 * radius * rng.uniform(0.7, 1.6), 0.05, 0.17)),
        neck_radius_m=radius,
        neck_height_m=0.0,
        base_radius_m=radius,
        base_height_m=0.0,
        rim_m=rng.uniform(0.0012, 0.0025),
        lid_recess_m=rng.uniform(0.002, 0.004),
        ribs=int(rng.integers(3, 9)) if rng.random() < 0.6 else 0,
        rib_depth_m=rng.uniform(0.0006, 0.0015),
    )


def can_profile(p: CanParams) -> np.ndarray:
    """(P, 2) (r, y) revolution profile of the can, from the bottom centre to the top centre."""
    return _beverage_profile(p) if p.style == "beverage" else _food_profile(p)


def can_parts(p: CanParams) -> list[Part]:
    """The can as one closed part."""
    return [revolve_profile(can_profile(p), SEGMENTS)]


def _beverage_profile(p: CanParams) -> np.ndarray:
    r, h, rim = p.radius_m, p.height_m, p.rim_m
    r_base, r_neck = p.base_radius_m, p.neck_radius_m
    dome = 0.6 * p.base_height_m
    # The domed bottom: the can stands on a ring at r_base, the centre is pushed up by `dome`.
    t = np.linspace(0.0, 1.0, 5)
    bottom = np.stack([0.85 * r_base * np.sin(t * np.pi / 2), dome * np.cos(t * np.pi / 2)], axis=1)
    t = np.linspace(0.0, 1.0, 5)
    base = np.stack([r_base + (r - r_base) * smooth_step(t), t * p.base_height_m], axis=1)
    base = np.concatenate([[[r_base * 0.97, 0.0]], base])
    y_neck = h - rim - p.neck_height_m
    t = np.linspace(0.0, 1.0, 6)
    neck = np.stack([r + (r_neck - r) * smooth_step(t), y_neck + t * p.neck_height_m], axis=1)
    r_rim_in = r_neck - rim
    top = np.array([[r_neck, h], [r_rim_in, h], [r_rim_in, h - p.lid_recess_m], [0.0, h - p.lid_recess_m]])
    return np.concatenate([bottom, base, neck, top])


def _food_profile(p: CanParams) -> np.ndarray:
    r, h, rim, recess = p.radius_m, p.height_m, p.rim_m, p.lid_recess_m
    r_lip, r_in = r + rim, r - rim
    rim_h = 2.0 * rim
    bottom = np.array([[0.0, recess], [r_in, recess], [r_in, 0.0], [r_lip, 0.0], [r_lip, rim_h], [r, rim_h + rim]])
    if p.ribs > 0:
        # Ribs span the middle 60 % of the body as smooth grooves, 4 samples each.
        y0, y1 = 0.2 * h, 0.8 * h
        y = np.linspace(y0, y1, 4 * p.ribs + 1)
        groove = np.sin(np.pi * (y - y0) / (y1 - y0) * p.ribs) ** 2
        body = np.stack([r - p.rib_depth_m * groove, y], axis=1)
    else:
        body = np.empty((0, 2))
    top = np.array([[r, h - rim_h - rim], [r_lip, h - rim_h], [r_lip, h], [r_in, h], [r_in, h - recess],
                    [0.0, h - recess]])
    return np.concatenate([bottom, body, top])
