"""Procedural bottles: closed solids of revolution with foot, body, shoulder, neck, lip and cap.

CONVENTIONS
- Canonical bottle frame (docs/conventions.md): axis = Y, cap toward +Y, metres. Built with
  the bottom at y = 0 and re-centred by shared/shapes/parts.py.
- Bottles are closed solids (the cap seals them), so the mesh is one watertight part.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fsnet.shared.shapes.parts import Part
from fsnet.shared.shapes.revolve import arc, revolve_profile, smooth_step

SEGMENTS = 40


@dataclass(frozen=True)
class BottleParams:
    """Shape of a bottle, metres.

    Attributes:
        height_m: total height, cap included.
        body_radius_m: radius of the body.
        waist: relative radial change at the middle of the body (< 0 a waist, > 0 a belly).
        foot_radius_m: fillet radius where the bottom meets the body.
        punt_m: depth of the dome pushed into the bottom (0 for a flat bottom).
        shoulder_fraction / neck_fraction: heights of the shoulder and of the neck as
            fractions of the height below the lip; the body takes the rest.
        shoulder_sharpness: > 1 a short round shoulder (beer), < 1 a long slope (wine).
        neck_radius_m: radius of the neck.
        lip_m: how far the lip bead stands out of the neck; lip_height_m its height.
        cap_height_m: height of the cap, 0 for a capless neck with a closed top.
        cap_overhang_m: how far the cap stands out of the neck.
    """

    height_m: float
    body_radius_m: float
    waist: float
    foot_radius_m: float
    punt_m: float
    shoulder_fraction: float
    neck_fraction: float
    shoulder_sharpness: float
    neck_radius_m: float
    lip_m: float
    lip_height_m: float
    cap_height_m: float
    cap_overhang_m: float


def sample_bottle_params(rng: np.random.Generator) -> BottleParams:
    """Draw a bottle: 14-32 cm tall, 5-11 cm across, from squat shoulders to long wine necks."""
    height = rng.uniform(0.14, 0.32)
    body_radius = float(np.clip(height * rng.uniform(0.14, 0.24), 0.025, 0.055))
    has_cap = rng.random() < 0.75
    return BottleParams(
        height_m=height,
        body_radius_m=body_radius,
        waist=rng.uniform(-0.12, 0.05) if rng.random() < 0.4 else 0.0,
        foot_radius_m=body_radius * rng.uniform(0.08, 0.3),
        punt_m=body_radius * rng.uniform(0.05, 0.3) if rng.random() < 0.4 else 0.0,
        shoulder_fraction=rng.uniform(0.1, 0.35),
        neck_fraction=rng.uniform(0.06, 0.33),
        shoulder_sharpness=rng.uniform(0.6, 2.2),
        neck_radius_m=max(body_radius * rng.uniform(0.22, 0.5), 0.009),
        lip_m=rng.uniform(0.0008, 0.0025),
        lip_height_m=rng.uniform(0.002, 0.006),
        cap_height_m=rng.uniform(0.012, 0.03) if has_cap else 0.0,
        cap_overhang_m=rng.uniform(0.0005, 0.003),
    )


def bottle_profile(p: BottleParams) -> np.ndarray:
    """(P, 2) (r, y) revolution profile of the bottle, from the bottom centre to the top centre."""
    r_body, r_neck, h = p.body_radius_m, p.neck_radius_m, p.height_m
    r_stand = r_body - p.foot_radius_m
    y_top = h - p.cap_height_m
    # A capped neck shows a few millimetres of thread between the lip bead and the cap.
    y_lip = y_top - (0.004 if p.cap_height_m > 0.0 else 0.0)
    y_lip_low = y_lip - p.lip_height_m
    y_neck = y_lip_low * (1.0 - p.neck_fraction)
    y_shoulder = y_neck - y_lip_low * p.shoulder_fraction

    if p.punt_m > 0.0:
        t = np.linspace(0.0, 1.0, 5)
        bottom = np.stack([0.8 * r_stand * np.sin(t * np.pi / 2), p.punt_m * np.cos(t * np.pi / 2)], axis=1)
        bottom = np.concatenate([bottom, [[r_stand, 0.0]]])
    else:
        bottom = np.array([[0.0, 0.0], [r_stand, 0.0]])
    foot = arc((r_stand, p.foot_radius_m), p.foot_radius_m, -np.pi / 2, 0.0, 5)[1:]

    t = np.linspace(0.0, 1.0, 6)[1:]
    y_body = p.foot_radius_m + t * (y_shoulder - p.foot_radius_m)
    body = np.stack([r_body * (1.0 + p.waist * np.sin(np.pi * t)), y_body], axis=1)
    t = np.linspace(0.0, 1.0, 9)[1:]
    shoulder = np.stack([r_body + (r_neck - r_body) * smooth_step(t, p.shoulder_sharpness),
                         y_shoulder + t * (y_neck - y_shoulder)], axis=1)

    r_lip = r_neck + p.lip_m
    neck = np.array([[r_neck, y_lip_low], [r_lip, y_lip_low], [r_lip, y_lip]])
    if p.cap_height_m > 0.0:
        r_cap = r_lip + p.cap_overhang_m
        round_m = min(0.002, 0.3 * p.cap_height_m)
        top = np.concatenate([
            [[r_neck, y_lip], [r_neck, y_top], [r_cap, y_top]],
            arc((r_cap - round_m, h - round_m), round_m, 0.0, np.pi / 2, 4),
            [[0.0, h]],
        ])
    else:
        top = np.array([[r_neck, y_lip], [r_neck, h], [0.0, h]])
    return np.concatenate([bottom, foot, body, shoulder, neck, top])


def bottle_parts(p: BottleParams) -> list[Part]:
    """The bottle as one closed part."""
    return [revolve_profile(bottle_profile(p), SEGMENTS)]
