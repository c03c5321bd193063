"""Procedural laptops: a wedge-shaped base with a keyboard deck, a lid with a bezel, an optional hinge barrel.

CONVENTIONS
- Canonical laptop frame (docs/conventions.md): the base lies in the X-Z plane at the
  bottom, its hinge edge parallel to X at the back (-Z), its front edge at +Z; the lid
  rises from the hinge. Metres. Built with the base's bottom at y = 0 and its footprint
  centred on the Y axis, then re-centred by shared/shapes/parts.py.
- The opening angle is measured at the hinge from the base's top (toward +Z, the front)
  to the lid's inner (display) face: 0 is closed (the lid lies on the deck), 90 deg is
  upright, more leans the lid back over -Z.
- Base and lid have rounded corners seen from above (plan view). The base's top slopes
  down toward the front (a wedge); its deck is a frame round a recessed keys plate. The lid
  is a back shell, a bezel frame on its inner face and a display panel recessed in the
  bezel. The lid's parts are built flat (closed) and turned about the hinge axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fsnet.shared.shapes.parts import Part, choose, rotation_x
from fsnet.shared.shapes.solids import extrude_convex, frame_prism, loft_convex, regular_polygon, rounded_rectangle

HINGE_SIDES = 16
#: Points per rounded corner of the plan outlines.
_ARC_POINTS = 4
#: Gap (metres) between a closed lid's bezel and the deck; the lid's root sinks this much and more
#: into the base.
_GAP_M = 0.0005

#: Opening-angle classes: (share, low deg, high deg); "closed" is exactly 0.
OPENING_CLASSES: dict[str, tuple[float, float, float]] = {
    "closed": (0.12, 0.0, 0.0),
    "ajar": (0.12, 3.0, 45.0),
    "partly": (0.08, 45.0, 70.0),
    "open": (0.58, 70.0, 135.0),
    "wide": (0.10, 135.0, 150.0),
}


@dataclass(frozen=True)
class LaptopParams:
    """Shape of a laptop, metres and radians.

    Attributes:
        width_m: along X (base and lid).
        depth_m: of the base, along Z.
        back_thickness_m / front_thickness_m: of the base at the hinge and at the front (the deck
            included).
        corner_radius_m: rounding of base and lid seen from above.
        edge_m: bevel of the base's bottom and top edges seen from the side.
        deck_m: height of the deck frame above the keys plate's surround; keys_recess_m how far
            the keys lie below the deck; keyboard_m: (width, depth) of the keyboard well, its
            back edge keyboard_back_m from the base's back.
        touchpad_m: (width, depth) of the touchpad in front of the keyboard, 0 width for none.
        lid_thickness_m: of the lid (shell, bezel and display together).
        bezel_m: (side, top, bottom) widths of the bezel round the display; bezel_height_m how
            far the bezel stands over the shell; display_inset_m how far the display lies below it.
        opening_rad: the hinge angle between the base's top and the lid.
        hinge_radius_m: radius of the hinge barrel along the back edge, 0 for none;
            hinge_length_m its length.
    """

    width_m: float
    depth_m: float
    back_thickness_m: float
    front_thickness_m: float
    corner_radius_m: float
    edge_m: float
    deck_m: float
    keys_recess_m: float
    keyboard_m: tuple[float, float]
    keyboard_back_m: float
    touchpad_m: tuple[float, float]
    lid_thickness_m: float
    bezel_m: tuple[float, float, float]
    bezel_height_m: float
    display_inset_m: float
    opening_rad: float
    hinge_radius_m: float
    hinge_length_m: float

    @property
    def lid_length_m(self) -> float:
        """From the hinge axis to the lid's far edge: a closed lid ends just behind the base's front."""
        return self.depth_m - self.lid_thickness_m * (1.0 + np.sin(self.slope_rad)) - 0.0003

    @property
    def slope_rad(self) -> float:
        """The angle of the base's top, down toward the front."""
        return float(np.arctan2(self.back_thickness_m - self.front_thickness_m, self.depth_m))


def sample_opening_deg(rng: np.random.Generator) -> float:
    """An opening angle: closed, ajar, partly, normally or wide open by OPENING_CLASSES' shares."""
    _, low, high = OPENING_CLASSES[choose(rng, {n: v[0] for n, v in OPENING_CLASSES.items()})]
    return float(rng.uniform(low, high)) if high > low else low


def sample_laptop_params(rng: np.random.Generator) -> LaptopParams:
    """Draw a laptop: 28-40 cm wide, 64-76 % as deep, base 8-25 mm, lid 4-10 mm, closed to 150 deg."""
    width = rng.uniform(0.28, 0.40)
    depth = width * rng.uniform(0.64, 0.76)
    back = rng.uniform(0.008, 0.025)
    has_hinge = rng.random() < 0.35
    keyboard = (width * rng.uniform(0.8, 0.92), depth * rng.uniform(0.36, 0.46))
    keyboard_back = depth * rng.uniform(0.06, 0.12)
    palm = depth - keyboard_back - keyboard[1]
    touchpad = (width * rng.uniform(0.3, 0.45), palm * rng.uniform(0.55, 0.75)) if rng.random() < 0.85 else (0.0, 0.0)
    bezel_height = rng.uniform(0.0006, 0.0015)
    return LaptopParams(
        width_m=width,
        depth_m=depth,
        back_thickness_m=back,
        front_thickness_m=back * rng.uniform(0.65, 1.0),
        corner_radius_m=rng.uniform(0.004, 0.016),
        edge_m=rng.uniform(0.0005, 0.0018),
        deck_m=rng.uniform(0.0008, 0.0015),
        keys_recess_m=rng.uniform(0.0002, 0.0006),
        keyboard_m=keyboard,
        keyboard_back_m=keyboard_back,
        touchpad_m=touchpad,
        # At most the base's thickness less 2 mm, so a lid leaning far back stays above the base's bottom.
        lid_thickness_m=rng.uniform(0.004, min(0.01, back - 0.002)),
        bezel_m=(rng.uniform(0.004, 0.012), rng.uniform(0.005, 0.015), rng.uniform(0.008, 0.025)),
        bezel_height_m=bezel_height,
        display_inset_m=bezel_height * rng.uniform(0.3, 0.8),
        opening_rad=np.deg2rad(sample_opening_deg(rng)),
        hinge_radius_m=back * rng.uniform(0.3, 0.45) if has_hinge else 0.0,
        hinge_length_m=width * rng.uniform(0.5, 0.9),
    )


def _on_base_top(part: Part, p: LaptopParams, scale_y: bool) -> Part:
    """Map a part built over the flat plane y = 1 (``scale_y``: y in [0, 1] is the base's thickness) or
    y = 0 (y a height over the top) onto the sloped top ``t(z)``; orientation preserving, winding kept."""
    v = part.vertices.copy()
    t = p.front_thickness_m + (p.back_thickness_m - p.front_thickness_m) * (p.depth_m / 2.0 - v[:, 2]) / p.depth_m
    v[:, 1] = v[:, 1] * t if scale_y else v[:, 1] + t
    return Part(v, part.faces)


def named_laptop_parts(p: LaptopParams) -> dict[str, Part]:
    """The closed parts by name: base, deck, keys, touchpad, lid_shell, bezel, display, hinge."""
    w, d = p.width_m, p.depth_m
    r, e, deck = p.corner_radius_m, p.edge_m, p.deck_m
    # Plan outlines are polygons in the (z, x) plane, the plane of a prism along Y.
    def plan(width: float, depth: float, z: float = 0.0, radius: float = r) -> np.ndarray:
        return rounded_rectangle(depth, width, radius, (z, 0.0), _ARC_POINTS)

    # The slab's top is at t(z) - deck, so the deck frame on it reaches t(z); built in unit height.
    slab_top = 1.0 - deck / p.back_thickness_m
    bevel = e / p.back_thickness_m
    slab = loft_convex([plan(w - 2 * e, d - 2 * e, radius=r - e), plan(w, d), plan(w, d),
                        plan(w - 2 * e, d - 2 * e, radius=r - e)],
                       [0.0, bevel, slab_top - bevel, slab_top], "y")
    parts = {"base": _on_base_top(slab, p, scale_y=True)}
    kw, kd = p.keyboard_m
    kz = -d / 2.0 + p.keyboard_back_m + kd / 2.0
    well = plan(kw, kd, kz, radius=0.004)
    parts["deck"] = _on_base_top(frame_prism(plan(w - 2 * e, d - 2 * e, radius=r - e), well, -deck - 0.0005, 0.0,
                                             "y"), p, scale_y=False)
    keys = plan(kw - 0.001, kd - 0.001, kz, radius=0.0035)
    parts["keys"] = _on_base_top(extrude_convex(keys, -deck - 0.0005, -p.keys_recess_m, "y"), p, scale_y=False)
    if p.touchpad_m[0] > 0.0:
        tw, td = p.touchpad_m
        tz = kz + kd / 2.0 + (d / 2.0 - kz - kd / 2.0) / 2.0
        parts["touchpad"] = _on_base_top(extrude_convex(plan(tw, td, tz, radius=0.003), -0.0005, 0.0002, "y"), p,
                                         scale_y=False)
    parts.update(_lid_parts(p))
    if p.hinge_radius_m > 0.0:
        centre = (p.back_thickness_m, -d / 2.0 + p.hinge_radius_m)
        barrel = regular_polygon(p.hinge_radius_m, HINGE_SIDES, centre)
        parts["hinge"] = extrude_convex(barrel, -p.hinge_length_m / 2.0, p.hinge_length_m / 2.0, "x")
    return parts


def _lid_parts(p: LaptopParams) -> dict[str, Part]:
    """Shell, bezel and display, built closed (inner face down on y = 0, along +Z from the hinge) and turned."""
    w, t, length = p.width_m, p.lid_thickness_m, p.lid_length_m
    # The root reaches behind the hinge axis so that, upright, it sinks into the base.
    root = min(t, p.deck_m + _GAP_M + 0.0015)
    z0, z1 = -root, length
    r = p.corner_radius_m
    zc = (z0 + z1) / 2.0
    outline = rounded_rectangle(z1 - z0, w, r, (zc, 0.0), _ARC_POINTS)
    side, top, bottom = p.bezel_m
    dz0, dz1 = z0 + bottom, z1 - top
    opening = rounded_rectangle(dz1 - dz0, w - 2 * side, 0.003, ((dz0 + dz1) / 2.0, 0.0), _ARC_POINTS)
    display = rounded_rectangle(dz1 - dz0 - 0.0006, w - 2 * side - 0.0006, 0.0027, ((dz0 + dz1) / 2.0, 0.0),
                                _ARC_POINTS)
    bezel_h = p.bezel_height_m
    edge = min(0.4 * (t - bezel_h), 0.0015)
    inset = rounded_rectangle(z1 - z0 - 2 * edge, w - 2 * edge, r - edge, (zc, 0.0), _ARC_POINTS)
    local = {
        "lid_shell": loft_convex([outline, outline, inset], [bezel_h - 0.0005, t - edge, t], "y"),
        "bezel": frame_prism(outline, opening, 0.0, bezel_h, "y"),
        "display": extrude_convex(display, p.display_inset_m, bezel_h + 0.0003, "y"),
    }
    # Hinge axis: the back of the deck, a closed lid's bezel just over the deck.
    pivot = np.array([0.0, p.back_thickness_m + _GAP_M, -p.depth_m / 2.0 + t])
    turn = rotation_x(-(p.opening_rad - p.slope_rad))
    return {name: part.transformed(turn, pivot) for name, part in local.items()}


def laptop_parts(p: LaptopParams) -> list[Part]:
    """The laptop's closed parts (named_laptop_parts' values, base first)."""
    return list(named_laptop_parts(p).values())
