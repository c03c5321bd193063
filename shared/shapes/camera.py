"""Procedural cameras: compact, mirrorless and DSLR bodies with lens barrel, grip and viewfinder hump.

CONVENTIONS
- Canonical camera frame (docs/conventions.md): lens (optical axis) toward +Z, top plate
  toward +Y, metres. Seen from behind (looking along +Z) +X is on the left, so the grip,
  held in the right hand, is on the -X side. Built with the body's bottom at y = 0 and
  its centre on the Y axis, then re-centred by shared/shapes/parts.py.
- The lens is a solid of revolution about an axis parallel to Z whose front rim is the
  single ring of vertices furthest toward +Z; the glass sits recessed behind it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from fsnet.shared.shapes.parts import Part, rotation_x
from fsnet.shared.shapes.revolve import revolve_profile
from fsnet.shared.shapes.solids import extrude_convex, rectangle, regular_polygon, rounded_polygon

LENS_SEGMENTS = 40
#: How deep (metres) attached parts are sunk into the body so no crack shows.
_SINK_M = 0.002

Style = Literal["compact", "mirrorless", "dslr"]

#: Per style: body width, height, depth, lens radius, lens length (min, max), metres.
_STYLE_RANGES_M: dict[str, dict[str, tuple[float, float]]] = {
    "compact": {"width": (0.09, 0.12), "height": (0.055, 0.07), "depth": (0.025, 0.04),
                "lens_radius": (0.016, 0.025), "lens_length": (0.02, 0.045)},
    "mirrorless": {"width": (0.11, 0.135), "height": (0.065, 0.085), "depth": (0.035, 0.05),
                   "lens_radius": (0.025, 0.035), "lens_length": (0.03, 0.09)},
    "dslr": {"width": (0.12, 0.15), "height": (0.085, 0.11), "depth": (0.06, 0.08),
             "lens_radius": (0.03, 0.042), "lens_length": (0.05, 0.14)},
}


@dataclass(frozen=True)
class CameraParams:
    """Shape of a camera, metres.

    Attributes:
        style: "compact", "mirrorless" or "dslr".
        width_m / height_m / depth_m: the body box (without lens, grip, hump).
        corner_radius_m: rounding of the body seen from the front.
        lens_radius_m / lens_length_m: the main barrel and how far the lens stands out.
        lens_x_m / lens_y_m: lens axis position relative to the body's front-face centre.
        mount_m: extra radius of the mount ring at the lens base.
        focus_ring_m: extra radius of a focus ring round the middle of the barrel, 0 for none.
        hood_m: extra radius of the front of the lens.
        recess_m: how far the glass sits behind the front rim.
        grip_width_m / grip_depth_m: the hand grip on the -X end, 0 for none.
        hump_width_m / hump_height_m: the viewfinder hump over the lens, 0 for none.
        button_radius_m: the shutter button on top of the grip side.
    """

    style: Style
    width_m: float
    height_m: float
    depth_m: float
    corner_radius_m: float
    lens_radius_m: float
    lens_length_m: float
    lens_x_m: float
    lens_y_m: float
    mount_m: float
    focus_ring_m: float
    hood_m: float
    recess_m: float
    grip_width_m: float
    grip_depth_m: float
    hump_width_m: float
    hump_height_m: float
    button_radius_m: float


def sample_camera_params(rng: np.random.Generator) -> CameraParams:
    """Draw a camera: DSLR (half), mirrorless (30 %) or compact (20 %), see ``_STYLE_RANGES_M``."""
    style: Style = ("dslr", "mirrorless", "compact")[int(rng.choice(3, p=[0.5, 0.3, 0.2]))]
    ranges = _STYLE_RANGES_M[style]
    width, height, depth = (rng.uniform(*ranges[k]) for k in ("width", "height", "depth"))
    has_grip = style == "dslr" or rng.random() < (0.8 if style == "mirrorless" else 0.4)
    grip_width = width * rng.uniform(0.18, 0.26) if has_grip else 0.0
    grip_depth = rng.uniform(0.008, 0.025) if has_grip else 0.0
    mount, hood = rng.uniform(0.001, 0.005), rng.uniform(0.0, 0.006)
    lens_radius = min(rng.uniform(*ranges["lens_radius"]), 0.5 * height - 0.003 - max(mount, hood))
    outer_radius = lens_radius + max(mount, hood)
    # The lens stays clear of the grip and inside the body's outline.
    x_min = -width / 2.0 + grip_width + outer_radius + 0.003
    x_max = width / 2.0 - outer_radius - 0.003
    lens_x = float(np.clip(width * rng.uniform(0.0, 0.25 if style == "compact" else 0.1), x_min, x_max))
    y_room = height / 2.0 - outer_radius - 0.002
    has_hump = style == "dslr" or (style == "mirrorless" and rng.random() < 0.6)
    hump_width = width * rng.uniform(0.3, 0.45) if has_hump else 0.0
    return CameraParams(
        style=style,
        width_m=width,
        height_m=height,
        depth_m=depth,
        corner_radius_m=rng.uniform(0.004, 0.015),
        lens_radius_m=lens_radius,
        # The lens always stands out further than the grip: the front rim is the +Z extreme.
        lens_length_m=max(rng.uniform(*ranges["lens_length"]), grip_depth + 0.008),
        lens_x_m=lens_x,
        lens_y_m=rng.uniform(-y_room, min(y_room, 0.05 * height)),
        mount_m=mount,
        focus_ring_m=rng.uniform(0.001, 0.003) if rng.random() < 0.6 else 0.0,
        hood_m=hood,
        recess_m=rng.uniform(0.002, 0.01),
        grip_width_m=grip_width,
        grip_depth_m=grip_depth,
        hump_width_m=min(hump_width, 2.0 * (width / 2.0 - abs(lens_x)) - 0.004),
        hump_height_m=rng.uniform(0.012, 0.03) if has_hump else 0.0,
        button_radius_m=rng.uniform(0.004, 0.006),
    )


def lens_profile(p: CameraParams) -> np.ndarray:
    """(P, 2) (r, axial) profile of the lens, axial 0 at its sunk base, front rim last before the glass."""
    r, length = p.lens_radius_m, p.lens_length_m + _SINK_M
    r_mount, r_hood, r_ring = r + p.mount_m, r + p.hood_m, r + p.focus_ring_m
    mount_end = _SINK_M + min(0.006, 0.2 * p.lens_length_m)
    points = [[0.0, 0.0], [r_mount, 0.0], [r_mount, mount_end], [r, mount_end]]
    if p.focus_ring_m > 0.0:
        points += [[r, mount_end + 0.3 * (length - mount_end)], [r_ring, mount_end + 0.35 * (length - mount_end)],
                   [r_ring, mount_end + 0.6 * (length - mount_end)], [r, mount_end + 0.65 * (length - mount_end)]]
    hood_start = length - min(0.015, 0.25 * p.lens_length_m)
    # Recessing the glass no deeper than the hood keeps it from cutting through the barrel.
    recess = min(p.recess_m, 0.8 * (length - hood_start))
    points += [[r, hood_start], [r_hood, hood_start + 0.5 * p.hood_m], [r_hood, length],
               [0.8 * r, length - recess], [0.0, length - recess]]
    return np.asarray(points, dtype=np.float64)


def camera_parts(p: CameraParams) -> list[Part]:
    """Body, lens and, by style, grip, hump and shutter button, each a closed part."""
    w, h, d = p.width_m, p.height_m, p.depth_m
    front = rounded_polygon(rectangle(w, h, (0.0, h / 2.0)), p.corner_radius_m)
    parts = [extrude_convex(front, -d / 2.0, d / 2.0, "z")]

    lens = revolve_profile(lens_profile(p), LENS_SEGMENTS)
    lens_base = np.array([p.lens_x_m, h / 2.0 + p.lens_y_m, d / 2.0 - _SINK_M])
    parts.append(lens.transformed(rotation_x(np.pi / 2.0), lens_base))

    if p.grip_width_m > 0.0:
        gw = p.grip_width_m
        grip = rounded_polygon(rectangle(gw, 0.92 * h, (-w / 2.0 + gw / 2.0, h / 2.0)), 0.45 * gw)
        parts.append(extrude_convex(grip, d / 2.0 - _SINK_M, d / 2.0 + p.grip_depth_m, "z"))
    if p.hump_height_m > 0.0:
        hw, top = p.hump_width_m / 2.0, h + p.hump_height_m
        x = p.lens_x_m
        hump = np.array([[x - hw, h - _SINK_M], [x + hw, h - _SINK_M], [x + 0.55 * hw, top], [x - 0.55 * hw, top]])
        hump = rounded_polygon(hump, 0.25 * p.hump_height_m, arc_points=4)
        parts.append(extrude_convex(hump, -0.4 * d, 0.45 * d, "z"))
    button_x = -w / 2.0 + max(p.grip_width_m, 0.02) / 2.0 + 0.004
    # A prism along Y has its polygon in the (z, x) plane.
    button = regular_polygon(p.button_radius_m, 12, (0.2 * d, button_x))
    parts.append(extrude_convex(button, h - _SINK_M, h + 0.003, "y"))
    return parts
