"""Procedural mugs: an open thin-walled body of revolution and a swept handle on its +X side.

CONVENTIONS
- Canonical mug frame (docs/conventions.md): body axis parallel to Y, opening toward +Y,
  handle toward +X in the X-Y plane (z = 0), metres. Built with the body axis on Y and the
  bottom at y = 0; shared/shapes/parts.py re-centres the whole (handle included), which
  moves the body axis toward -X.
- The handle is a separate closed tube whose two flat ends are sunk into the wall: every
  point of an end cap lies between the inner and the outer wall, so neither the cap nor the
  tube inside the wall can be seen, from outside or from inside the mug.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fsnet.shared.shapes.parts import Part, choose
from fsnet.shared.shapes.revolve import revolve_profile
from fsnet.shared.shapes.solids import min_curvature_radius_m, sweep_tube
from fsnet.shared.shapes.vessel import VesselParams, VesselProfile, vessel_profile

SEGMENTS = 48
HANDLE_SIDES = 12
HANDLE_POINTS = 25
#: Points on each wall curve of the body's profile.
WALL_POINTS = 12
#: Clearance (metres) between a sunk handle end and either face of the wall.
_WALL_CLEARANCE_M = 3e-4


@dataclass(frozen=True)
class HandleParams:
    """Shape of a mug handle, metres.

    Attributes:
        top_m / bottom_m: heights of the upper and lower attachment on the body.
        reach_m: how far the handle's centreline stands out of the wall.
        squareness: superellipse exponent of the centreline: 2 a round C, 3-4 a D, 5+ square.
        skew: > 0 widens the upper half of the loop (an ear), < 0 the lower half.
        half_width_m: half the tube's thickness in the handle plane.
        half_depth_m: half the tube's width across the handle plane (along Z).
        roundness: superellipse exponent of the tube's cross-section.
    """

    top_m: float
    bottom_m: float
    reach_m: float
    squareness: float
    skew: float
    half_width_m: float
    half_depth_m: float
    roundness: float


@dataclass(frozen=True)
class MugParams:
    """A mug: its body and its handle, and the names of their styles (BODY_STYLES, HANDLE_STYLES)."""

    body: VesselParams
    handle: HandleParams
    style: str = "standard"
    handle_style: str = "d"


#: Body styles: share, widest outer radius, wall height (foot excluded), flare (rim radius over bottom
#: radius, minus one), wall thickness, foot-ring probability (metres). Sources: docs/shapes.md.
BODY_STYLES: dict[str, dict] = {
    "standard": dict(share=0.42, radius=(0.038, 0.0445), height=(0.082, 0.1), flare=(-0.08, 0.08),
                     wall=(0.0035, 0.0065), foot=0.25),
    "tall": dict(share=0.22, radius=(0.041, 0.047), height=(0.1, 0.12), flare=(-0.06, 0.1),
                 wall=(0.0035, 0.0065), foot=0.25),
    "tapered": dict(share=0.14, radius=(0.042, 0.05), height=(0.09, 0.13), flare=(0.15, 0.35),
                    wall=(0.0035, 0.006), foot=0.2),
    "belly": dict(share=0.12, radius=(0.04, 0.05), height=(0.075, 0.105), flare=(-0.25, -0.1),
                  wall=(0.0035, 0.0065), foot=0.3),
    "espresso": dict(share=0.1, radius=(0.028, 0.034), height=(0.05, 0.064), flare=(-0.05, 0.15),
                     wall=(0.004, 0.0065), foot=0.7),
}

#: Handle styles: share (espresso cups always take "finger"), attachments as fractions of the wall
#: height, reach, squareness, skew, half thickness in the handle plane (metres).
HANDLE_STYLES: dict[str, dict] = {
    "round": dict(share=0.22, top=(0.72, 0.86), bottom=(0.18, 0.35), reach=(0.02, 0.032), square=(2.0, 2.5),
                  skew=(-0.1, 0.1), half_width=(0.004, 0.006)),
    "d": dict(share=0.3, top=(0.72, 0.86), bottom=(0.18, 0.4), reach=(0.018, 0.035), square=(3.0, 4.0),
              skew=(-0.15, 0.3), half_width=(0.004, 0.0065)),
    "square": dict(share=0.16, top=(0.72, 0.86), bottom=(0.2, 0.4), reach=(0.02, 0.03), square=(4.5, 6.0),
                   skew=(-0.1, 0.15), half_width=(0.004, 0.006)),
    "ear": dict(share=0.14, top=(0.8, 0.9), bottom=(0.45, 0.6), reach=(0.018, 0.028), square=(2.5, 4.0),
                skew=(0.25, 0.45), half_width=(0.0035, 0.0055)),
    "large": dict(share=0.18, top=(0.8, 0.9), bottom=(0.1, 0.25), reach=(0.035, 0.048), square=(2.5, 4.0),
                  skew=(-0.1, 0.2), half_width=(0.006, 0.008)),
    "finger": dict(share=0.0, top=(0.7, 0.85), bottom=(0.35, 0.5), reach=(0.012, 0.018), square=(2.0, 3.5),
                   skew=(-0.1, 0.2), half_width=(0.0025, 0.0035)),
}


def sample_mug_params(rng: np.random.Generator) -> MugParams:
    """Draw a mug: a body style (BODY_STYLES), an optional foot ring, a handle style (HANDLE_STYLES)."""
    style_name = choose(rng, {n: v["share"] for n, v in BODY_STYLES.items()})
    style = BODY_STYLES[style_name]
    widest_radius = rng.uniform(*style["radius"])
    height = rng.uniform(*style["height"])
    wall = rng.uniform(*style["wall"])
    flare = rng.uniform(*style["flare"])
    has_foot = rng.random() < style["foot"]
    core_radius = widest_radius / max(1.0 + flare, 1.0)
    # A foot ring sits under a wide flat base, inside the bottom's edge.
    base_fraction = rng.uniform(0.55, 0.75) if has_foot else rng.uniform(0.0, 0.4)
    foot_width = rng.uniform(0.003, 0.007)
    body = VesselParams(
        # A mug that narrows upward (flare < 0) is widest at the bottom.
        rim_radius_m=widest_radius * min(1.0 + flare, 1.0),
        wall_height_m=height,
        base_fraction=base_fraction,
        exponent=rng.uniform(3.5, 10.0),
        flare=flare,
        flare_power=1.0,
        wall_m=wall,
        bottom_m=wall * rng.uniform(1.2, 2.0),
        rim="round" if rng.random() < 0.6 else "flat",
        foot_height_m=rng.uniform(0.002, 0.005) if has_foot else 0.0,
        foot_outer_radius_m=core_radius * base_fraction * rng.uniform(0.9, 1.0) if has_foot else 0.0,
        foot_width_m=foot_width if has_foot else 0.0,
    )
    kind = "finger" if style_name == "espresso" else choose(rng, {n: v["share"] for n, v in HANDLE_STYLES.items()})
    h = HANDLE_STYLES[kind]
    half_width = rng.uniform(*h["half_width"])
    lift = body.foot_height_m
    handle = HandleParams(
        top_m=lift + height * rng.uniform(*h["top"]),
        bottom_m=lift + height * rng.uniform(*h["bottom"]),
        reach_m=rng.uniform(*h["reach"]),
        squareness=rng.uniform(*h["square"]),
        skew=rng.uniform(*h["skew"]),
        half_width_m=half_width,
        half_depth_m=half_width * rng.uniform(1.0, 1.9),
        roundness=rng.uniform(2.0, 3.5),
    )
    return MugParams(body, handle, style_name, kind)


def mug_parts(p: MugParams) -> tuple[list[Part], list[Part]]:
    """The body part and the handle part of the mug (handle second, for ``handle_faces``)."""
    profile = vessel_profile(p.body, WALL_POINTS)
    body = revolve_profile(profile.profile_ry, SEGMENTS)
    return [body], [handle_part(p.handle, profile)]


def handle_part(h: HandleParams, body: VesselProfile) -> Part:
    """The handle tube, with both ends sunk into the wall of ``body`` on the +X side.

    The loop leaves the wall at its outer surface; at each end a straight stub runs from
    there along -X into the wall and ends in a flat cap at ``x_end``. The cap's corners at
    z = +-half_depth must stay inside the outer facets and its centre outside the inner
    wall; the cap is put as far out as the first allows, and the tube is made flatter
    (smaller ``half_depth``) where a thin wall leaves no room otherwise. A lower
    attachment on the rounded bottom corner, where the wall curves away, moves up until
    the wall can hold it.
    """
    half_width, half_depth = h.half_width_m, h.half_depth_m
    top = _attachment(body, h.top_m, half_width)
    bottom_m = h.bottom_m
    bottom = _attachment(body, bottom_m, half_width)
    while bottom is None and bottom_m < h.top_m - 4.0 * half_width:
        bottom_m += 0.001
        bottom = _attachment(body, bottom_m, half_width)
    if top is None or bottom is None:
        raise ValueError(f"mug wall ({body.outer_wall[-1, 0] - body.inner_wall[-1, 0]:.4f} m at the rim) "
                         "too thin to hold a handle")
    (top_facet, top_cavity, top_wall), (bottom_facet, bottom_cavity, bottom_wall) = top, bottom
    half_depth = min(half_depth, np.sqrt(top_facet**2 - top_cavity**2),
                     np.sqrt(bottom_facet**2 - bottom_cavity**2))
    x_top, x_bottom = np.sqrt(top_facet**2 - half_depth**2), np.sqrt(bottom_facet**2 - half_depth**2)
    loop = _handle_loop(h.top_m, bottom_m, h, max(top_wall, bottom_wall))
    centerline = np.concatenate([[[x_top, h.top_m]], loop, [[x_bottom, bottom_m]]])
    # Keep the tube from folding through itself on the inside of its tightest bend.
    fold_limit = 0.8 * min_curvature_radius_m(centerline)
    if half_width > fold_limit:
        half_depth *= fold_limit / half_width
        half_width = fold_limit
    return sweep_tube(centerline, half_width, half_depth, HANDLE_SIDES, h.roundness)


def _attachment(body: VesselProfile, y_m: float, half_width_m: float) -> tuple[float, float, float] | None:
    """Room for a handle end at height ``y_m``: (outer facet radius, cavity radius, outer wall radius).

    The two radii already include the clearance; None when they leave no room.
    """
    y = np.linspace(y_m - half_width_m, y_m + half_width_m, 9)
    r_out = np.interp(y, body.outer_wall[:, 1], body.outer_wall[:, 0])
    # Below the inner bottom there is no cavity, hence left=0.
    r_in = np.interp(y, body.inner_wall[:, 1], body.inner_wall[:, 0], left=0.0)
    # The body's facets lie inside its true circle by up to r (1 - cos(pi / segments)).
    r_facet = r_out.min() * np.cos(np.pi / SEGMENTS) - _WALL_CLEARANCE_M
    r_cavity = r_in.max() + _WALL_CLEARANCE_M
    return (r_facet, r_cavity, r_out.max()) if r_facet > r_cavity else None


def _handle_loop(top_m: float, bottom_m: float, h: HandleParams, x_wall_m: float) -> np.ndarray:
    """(HANDLE_POINTS, 2) loop from the upper to the lower attachment, bulging toward +X."""
    theta = np.linspace(np.pi / 2, -np.pi / 2, HANDLE_POINTS)
    e = 2.0 / h.squareness
    cos_t, sin_t = np.cos(theta), np.sin(theta)
    half_span = (top_m - bottom_m) / 2.0
    x = x_wall_m + h.reach_m * np.abs(cos_t) ** e * (1.0 + h.skew * sin_t)
    y = (top_m + bottom_m) / 2.0 + half_span * np.sign(sin_t) * np.abs(sin_t) ** e
    return np.stack([x, y], axis=1)
