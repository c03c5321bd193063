"""Procedural cameras: DSLR, mirrorless, compact, rangefinder and film SLR bodies with a lens.

CONVENTIONS
- Canonical camera frame (docs/conventions.md): lens (optical axis) toward +Z, top plate
  toward +Y, metres. Seen from behind (looking along +Z) +X is on the left, so the grip,
  held in the right hand, is on the -X side. Built with the body's bottom at y = 0 and
  its centre on the Y axis, then re-centred by shared/shapes/parts.py.
- The lens is a solid of revolution about an axis parallel to Z whose front rim (of the
  barrel, or of its hood) is the single ring of vertices furthest toward +Z; the glass sits
  recessed behind it. Nothing else (grip, viewfinder window) reaches as far forward.
- A prism hump (DSLR, film SLR, most mirrorless) stands on the top plate over the lens axis;
  the hot shoe on top of it (or on the flat top plate) is centred on the lens axis too.
  Top dials stand on the top plate beside the hump; the shutter button on the grip's top.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from fsnet.shared.shapes.parts import Part, choose, rotation_x
from fsnet.shared.shapes.revolve import revolve_profile
from fsnet.shared.shapes.solids import extrude_convex, loft_convex, regular_polygon, rounded_rectangle

LENS_SEGMENTS = 40
DIAL_SIDES = 18
#: How deep (metres) attached parts are sunk into the body so no crack shows.
_SINK_M = 0.002
#: The most the lens (barrel and hood) stands out of the body, metres: a 24-105 mm zoom with its hood.
MAX_LENS_REACH_M = 0.165
#: Radial gap between a hood's inside and the lens's front ring, metres.
_HOOD_GAP_M = 0.0015
#: How far behind the lens's front a hood starts at least, metres (the grip stays behind it).
_HOOD_SEAT_M = 0.0045

Style = Literal["dslr", "mirrorless", "compact", "rangefinder", "film_slr"]
Hood = Literal["none", "round", "flared"]

#: Per style: share of the family, body width / height (top plate, hump excluded) / depth, corner
#: rounding seen from the front, lens radius, metres; grip probability and depth; hump probability
#: and height. Sources of the ranges: docs/shapes.md.
STYLES: dict[str, dict] = {
    "dslr": dict(share=0.28, width=(0.124, 0.152), height=(0.084, 0.102), depth=(0.052, 0.066),
                 corner=(0.006, 0.016), lens_radius=(0.032, 0.044), grip=1.0, grip_depth=(0.012, 0.024),
                 hump=1.0, hump_height=(0.014, 0.026)),
    "mirrorless": dict(share=0.27, width=(0.115, 0.14), height=(0.064, 0.085), depth=(0.034, 0.05),
                       corner=(0.004, 0.012), lens_radius=(0.028, 0.044), grip=0.9, grip_depth=(0.012, 0.028),
                       hump=0.7, hump_height=(0.01, 0.022)),
    "compact": dict(share=0.17, width=(0.095, 0.116), height=(0.054, 0.068), depth=(0.024, 0.036),
                    corner=(0.004, 0.012), lens_radius=(0.015, 0.025), grip=0.45, grip_depth=(0.003, 0.008),
                    hump=0.0, hump_height=(0.0, 0.0)),
    "rangefinder": dict(share=0.13, width=(0.125, 0.142), height=(0.07, 0.084), depth=(0.03, 0.042),
                        corner=(0.003, 0.008), lens_radius=(0.022, 0.03), grip=0.4, grip_depth=(0.003, 0.008),
                        hump=0.0, hump_height=(0.0, 0.0)),
    "film_slr": dict(share=0.15, width=(0.133, 0.146), height=(0.06, 0.072), depth=(0.04, 0.05),
                     corner=(0.003, 0.008), lens_radius=(0.027, 0.034), grip=0.25, grip_depth=(0.003, 0.008),
                     hump=1.0, hump_height=(0.02, 0.03)),
}
STYLE_NAMES: tuple[str, ...] = tuple(STYLES)

#: Lens classes of interchangeable lenses: share per style (dslr/mirrorless, film SLR), length range
#: (protrusion from the body's front, hood excluded) and hood probability.
LENS_CLASSES: dict[str, dict] = {
    "pancake": dict(share=(0.2, 0.15), length=(0.012, 0.03), hood=0.0),
    "standard": dict(share=(0.45, 0.7), length=(0.03, 0.08), hood=0.35),
    "zoom": dict(share=(0.35, 0.15), length=(0.08, 0.15), hood=0.55),
}


@dataclass(frozen=True)
class LensParams:
    """A lens, metres, axial lengths from the body's front face.

    Attributes:
        radius_m: main barrel radius; front_radius_m: radius of the front ring (>= radius_m).
        length_m: how far the barrel's front stands out of the body (hood excluded).
        mount_m / mount_length_m: extra radius and length of the mount ring at the base.
        rings: (start, end, extra radius) of raised focus / zoom rings, start and end as
            fractions of the barrel between mount and front ring.
        stages: (radius fraction, end fraction) of telescoping stages of a compact's zoom; one
            stage (1, 1) for an ordinary barrel.
        hood: "none", "round" (a cylinder) or "flared" (a cone widening forward: a petal hood
            seen as its envelope); hood_length_m its length beyond the barrel, hood_flare_m how
            much wider its rim is than its base, hood_wall_m its thickness.
        recess_m: how far the glass sits behind the barrel's front.
    """

    radius_m: float
    front_radius_m: float
    length_m: float
    mount_m: float
    mount_length_m: float
    rings: tuple[tuple[float, float, float], ...]
    stages: tuple[tuple[float, float], ...]
    hood: Hood
    hood_length_m: float
    hood_flare_m: float
    hood_wall_m: float
    recess_m: float

    @property
    def barrel_radius_m(self) -> float:
        """The widest radius of the barrel (mount, rings, front ring), hood excluded."""
        ring = max((e for _, _, e in self.rings), default=0.0)
        return max(self.radius_m + self.mount_m, self.radius_m + ring, self.front_radius_m)

    @property
    def outer_radius_m(self) -> float:
        """The widest radius of the lens, hood rim included."""
        hood = self.front_radius_m + self.hood_wall_m + _HOOD_GAP_M + self.hood_flare_m
        return max(self.barrel_radius_m, hood if self.hood != "none" else 0.0)

    @property
    def reach_m(self) -> float:
        """How far the lens (hood included) stands out of the body's front face."""
        return self.length_m + (self.hood_length_m if self.hood != "none" else 0.0)


@dataclass(frozen=True)
class Dial:
    """A round control on the top plate: centre (x, z), radius, height above its base y, base y."""

    x_m: float
    z_m: float
    radius_m: float
    height_m: float
    base_y_m: float


@dataclass(frozen=True)
class CameraParams:
    """Shape of a camera, metres.

    Attributes:
        style: one of STYLE_NAMES.
        width_m / height_m / depth_m: the body box (without lens, grip, hump, dials).
        corner_radius_m: rounding of the body seen from the front.
        lens: the lens; lens_x_m / lens_y_m its axis relative to the body's front-face centre.
        grip_width_m / grip_depth_m / grip_height_m: the hand grip on the -X end, 0 for none.
        hump_width_m / hump_height_m / hump_depth_m: the prism / viewfinder hump over the lens
            (width and depth at its base), 0 for none; hump_taper: its top's width over its base's.
        dials: the top controls (shutter button first, then mode / speed dials, rewind knob).
        hot_shoe_m: (width, depth, height) of the hot shoe, 0 width for none.
        eyecup_m: (width, height, depth) of the eyepiece on the back, 0 width for none.
        screen_m: (width, height, thickness) of the rear screen, 0 width for none.
        window_m: (width, height) of a rangefinder's viewfinder window on the front, 0 for none.
        crank: the film SLR's rewind crank arm on its knob (the last dial).
    """

    style: Style
    width_m: float
    height_m: float
    depth_m: float
    corner_radius_m: float
    lens: LensParams
    lens_x_m: float
    lens_y_m: float
    grip_width_m: float
    grip_depth_m: float
    grip_height_m: float
    hump_width_m: float
    hump_height_m: float
    hump_depth_m: float
    hump_taper: float
    dials: tuple[Dial, ...]
    hot_shoe_m: tuple[float, float, float]
    eyecup_m: tuple[float, float, float]
    screen_m: tuple[float, float, float]
    window_m: tuple[float, float]
    crank: bool


def sample_camera_params(rng: np.random.Generator) -> CameraParams:
    """Draw a camera: a style by STYLES' shares, then its body, lens and controls."""
    style: Style = choose(rng, {n: v["share"] for n, v in STYLES.items()})  # type: ignore[assignment]
    r = STYLES[style]
    width, height, depth = (rng.uniform(*r[k]) for k in ("width", "height", "depth"))
    has_grip = rng.random() < r["grip"]
    grip_width = width * (rng.uniform(0.18, 0.26) if style in ("dslr", "mirrorless") else rng.uniform(0.1, 0.16))
    grip_width = grip_width if has_grip else 0.0
    # The whole lens, hood included, fits in the body's height.
    lens = _sample_lens(rng, style, min(rng.uniform(*r["lens_radius"]), 0.5 * height - 0.004), 0.5 * height - 0.002)
    # A pancake lens still stands out further than the grip (and a hood starts in front of it):
    # the lens rim is the +Z extreme.
    grip_depth = min(rng.uniform(*r["grip_depth"]), lens.length_m - _HOOD_SEAT_M) if has_grip else 0.0
    outer = lens.barrel_radius_m
    # The barrel stays clear of the grip and inside the body's outline (a hood may overhang it, as
    # real hoods do).
    x_min = -width / 2.0 + grip_width + outer + 0.003
    x_max = width / 2.0 - outer - 0.003
    if style == "rangefinder":
        lens_x = -width * rng.uniform(0.03, 0.12)  # beside the viewfinder window, which is on +X
    else:
        lens_x = width * rng.uniform(0.0, 0.25 if style == "compact" else 0.08)
    lens_x = float(np.clip(lens_x, x_min, max(x_min, x_max)))
    y_room = max(0.0, height / 2.0 - lens.outer_radius_m - 0.002)
    lens_y = rng.uniform(-y_room, min(y_room, 0.05 * height))

    has_hump = rng.random() < r["hump"]
    hump_width = min(width * rng.uniform(0.3, 0.42), 2.0 * (width / 2.0 - abs(lens_x)) - 0.004) if has_hump else 0.0
    hump_height = rng.uniform(*r["hump_height"]) if has_hump else 0.0
    hump_depth = depth * rng.uniform(0.75, 0.95) if has_hump else 0.0
    hump_taper = rng.uniform(0.35, 0.6) if style == "film_slr" else rng.uniform(0.5, 0.8)
    dials = _sample_dials(rng, style, width, height, depth, lens_x, hump_width, grip_width, grip_depth)
    top = height + hump_height
    hot_shoe = (rng.uniform(0.018, 0.021), rng.uniform(0.016, 0.02), rng.uniform(0.002, 0.004))
    if not has_hump and style == "compact":
        hot_shoe = (0.0, 0.0, 0.0)
    screen = (width * rng.uniform(0.5, 0.65), height * rng.uniform(0.55, 0.75), rng.uniform(0.001, 0.003))
    if style == "film_slr":
        screen = (0.0, 0.0, 0.0)
    if has_hump:
        eyecup = (rng.uniform(0.02, 0.03), min(rng.uniform(0.016, 0.024), 0.4 * top), rng.uniform(0.004, 0.012))
    elif style in ("mirrorless", "rangefinder"):
        eyecup = (rng.uniform(0.014, 0.02), rng.uniform(0.01, 0.014), rng.uniform(0.002, 0.006))
    else:
        eyecup = (0.0, 0.0, 0.0)
    window = (0.0, 0.0)
    if style == "rangefinder":
        # The window keeps clear of the barrel, toward the +X end.
        room = width / 2.0 - 0.008 - (lens_x + outer + 0.003)
        window = (min(rng.uniform(0.016, 0.026), room), rng.uniform(0.01, 0.016)) if room > 0.008 else (0.0, 0.0)
    return CameraParams(
        style=style, width_m=width, height_m=height, depth_m=depth,
        corner_radius_m=rng.uniform(*r["corner"]), lens=lens, lens_x_m=lens_x, lens_y_m=lens_y,
        grip_width_m=grip_width, grip_depth_m=grip_depth,
        grip_height_m=height * rng.uniform(0.85, 0.95) if has_grip else 0.0,
        hump_width_m=hump_width, hump_height_m=hump_height, hump_depth_m=hump_depth, hump_taper=hump_taper,
        dials=dials, hot_shoe_m=hot_shoe, eyecup_m=eyecup, screen_m=screen, window_m=window,
        crank=style == "film_slr",
    )


def _sample_lens(rng: np.random.Generator, style: Style, radius: float, max_outer: float) -> LensParams:
    """A lens for the style: interchangeable (pancake / standard / zoom), compact zoom or rangefinder prime.

    Its outer radius (mount, rings, front, hood) stays within ``max_outer``.
    """
    mount = min(rng.uniform(0.001, 0.005), max_outer - radius)
    rings: list[tuple[float, float, float]] = []
    stages: tuple[tuple[float, float], ...] = ((1.0, 1.0),)
    front = radius
    hood_p = 0.0
    if style == "compact":
        length = rng.uniform(0.008, 0.045)
        n_stages = int(rng.integers(1, 4))
        ends = np.sort(rng.uniform(0.25, 0.9, n_stages - 1)).tolist() + [1.0]
        stages = tuple((1.0 - 0.12 * k, e) for k, e in enumerate(ends))
        front = radius * stages[-1][0]
        mount = rng.uniform(0.001, 0.003)
    elif style == "rangefinder":
        length = rng.uniform(0.015, 0.05)
        hood_p = 0.25
        if rng.random() < 0.7:
            rings.append((0.15, 0.45, rng.uniform(0.0008, 0.002)))
    else:
        column = 1 if style == "film_slr" else 0
        kind = choose(rng, {n: v["share"][column] for n, v in LENS_CLASSES.items()})
        length = rng.uniform(*LENS_CLASSES[kind]["length"])
        if style == "film_slr":
            length = min(length, 0.11)
        hood_p = LENS_CLASSES[kind]["hood"]
        if kind == "zoom":
            front = min(radius * rng.uniform(1.0, 1.12), max_outer)
            rings.append((0.12, 0.45, rng.uniform(0.0008, 0.0025)))  # zoom ring
            rings.append((0.6, 0.8, rng.uniform(0.0005, 0.0015)))  # focus ring
        elif kind == "standard" and rng.random() < 0.7:
            rings.append((rng.uniform(0.2, 0.4), rng.uniform(0.55, 0.8), rng.uniform(0.0005, 0.002)))
    hood: Hood = "none"
    hood_length = hood_flare = 0.0
    if rng.random() < hood_p:
        hood = "round" if rng.random() < 0.4 else "flared"
        hood_length = rng.uniform(0.015, 0.04) if hood == "round" else rng.uniform(0.025, 0.05)
        hood_length = min(hood_length, MAX_LENS_REACH_M - length)
        hood_flare = rng.uniform(0.0, 0.002) if hood == "round" else rng.uniform(0.006, 0.016)
        wall_room = max_outer - front - _HOOD_GAP_M - 0.002
        if wall_room < 0.0:
            hood, hood_length = "none", 0.0
        elif hood == "flared" and wall_room < 0.005:
            hood, hood_flare = "round", min(hood_flare, 0.002)  # no room to flare within the body's height
        hood_flare = max(0.0, min(hood_flare, wall_room))
    return LensParams(
        radius_m=radius, front_radius_m=front, length_m=length, mount_m=mount,
        mount_length_m=min(rng.uniform(0.003, 0.007), 0.25 * length),
        rings=tuple((a0, a1, min(extra, max_outer - radius)) for a0, a1, extra in rings), stages=stages,
        hood=hood, hood_length_m=hood_length, hood_flare_m=hood_flare, hood_wall_m=rng.uniform(0.0012, 0.0018),
        recess_m=rng.uniform(0.002, 0.008),
    )


def _sample_dials(rng: np.random.Generator, style: Style, width: float, height: float, depth: float,
                  lens_x: float, hump_width: float, grip_width: float, grip_depth: float) -> tuple[Dial, ...]:
    """The shutter button (on the grip's top, or the top plate's -X end), then the dials beside the hump."""
    button_r = rng.uniform(0.004, 0.0065)
    if grip_width > 0.0 and grip_depth > 0.008:
        button_x = -width / 2.0 + grip_width / 2.0
        button_z = depth / 2.0 + 0.4 * grip_depth
    else:
        button_x = -width / 2.0 + max(grip_width, 0.02) / 2.0 + 0.004
        button_z = rng.uniform(0.0, 0.3) * depth
    dials = [Dial(button_x, button_z, button_r, rng.uniform(0.002, 0.004), height)]
    # Room on the top plate on either side of the hump (or of the lens axis, without one).
    half = max(hump_width / 2.0, 0.012)
    plus_room = (lens_x + half + 0.002, width / 2.0 - 0.003)
    minus_room = (button_x + button_r + 0.004, lens_x - half - 0.002)
    if style == "compact":
        if rng.random() < 0.6:
            dials.append(_dial_in(rng, plus_room, depth, height, (0.006, 0.01), (0.002, 0.004)))
    elif style == "film_slr":
        dials.append(_dial_in(rng, minus_room, depth, height, (0.01, 0.013), (0.004, 0.007)))  # shutter speed
        dials.append(_dial_in(rng, plus_room, depth, height, (0.008, 0.011), (0.005, 0.009)))  # rewind knob
    else:
        dials.append(_dial_in(rng, plus_room, depth, height, (0.01, 0.015), (0.005, 0.009)))  # mode dial
        if rng.random() < 0.6:
            dials.append(_dial_in(rng, minus_room, depth, height, (0.008, 0.012), (0.003, 0.006)))
    return tuple(d for d in dials if d.radius_m > 0.0)


def _dial_in(rng: np.random.Generator, x_room: tuple[float, float], depth: float, height: float,
             radius: tuple[float, float], tall: tuple[float, float]) -> Dial:
    """A dial inside ``x_room`` on the top plate (radius 0 when the room is too narrow)."""
    r = min(rng.uniform(*radius), (x_room[1] - x_room[0]) / 2.0, 0.45 * depth)
    if r < 0.004:
        return Dial(0.0, 0.0, 0.0, 0.0, height)
    x = x_room[0] + r + rng.random() * max(0.0, x_room[1] - x_room[0] - 2.0 * r)
    z = (rng.random() - 0.5) * max(0.0, depth - 2.0 * r - 0.004)
    return Dial(x, z, r, rng.uniform(*tall), height)


def lens_profile(lens: LensParams) -> np.ndarray:
    """(P, 2) (r, axial) profile of the lens, axial 0 at its base sunk _SINK_M into the body.

    Outside: mount ring, barrel (telescoping stages, raised rings), front ring, then the hood
    if any; the front rim is the one point with the largest axial; inside: down to the glass.
    """
    r, base = lens.radius_m, _SINK_M
    front_len = min(0.006, 0.3 * lens.length_m)
    front_start = base + lens.length_m - front_len
    fr = lens.front_radius_m
    last_r = r * lens.stages[-1][0]
    barrel_end = front_start - (0.5 * front_len if fr > last_r else 0.0)
    mount_end = base + lens.mount_length_m
    points = [[0.0, 0.0], [r + lens.mount_m, 0.0], [r + lens.mount_m, mount_end]]
    span = barrel_end - mount_end
    for k, (frac, end) in enumerate(lens.stages):
        stage_r = r * frac
        stage_start = mount_end if k == 0 else mount_end + lens.stages[k - 1][1] * span
        points.append([stage_r, stage_start])
        if k == 0:
            for a0, a1, extra in lens.rings:
                s0, s1 = stage_start + a0 * span, stage_start + a1 * span
                chamfer = min(extra, 0.2 * (s1 - s0))
                points += [[r, s0], [r + extra, s0 + chamfer], [r + extra, s1 - chamfer], [r, s1]]
        points.append([stage_r, mount_end + end * span])
    points.append([fr, front_start])
    front = base + lens.length_m
    if lens.hood == "none":
        # The front rim, then a bevelled inner lip down to the glass.
        recess = min(lens.recess_m, 0.8 * front_len)
        lip = min(0.0015, 0.2 * fr)
        points += [[fr, front], [fr - lip, front - 0.5 * lip], [0.8 * fr, front - recess], [0.0, front - recess]]
    else:
        wall = lens.hood_wall_m
        h_base = fr + _HOOD_GAP_M + wall
        h_rim = h_base + lens.hood_flare_m
        rim = front + lens.hood_length_m
        seat = front - min(0.7 * front_len, _HOOD_SEAT_M - 0.0005)
        # Out over the front ring, up the hood, over its bevelled rim, down its inside to the glass.
        points += [[fr, seat], [h_base, seat], [h_rim, rim], [h_rim - wall, rim - 0.5 * wall],
                   [h_base - wall, front], [0.8 * fr, front - min(lens.recess_m, 0.6 * front_len)],
                   [0.0, front - min(lens.recess_m, 0.6 * front_len)]]
    return np.asarray(points, dtype=np.float64)


def _post(x: float, z: float, radius: float, y0: float, y1: float, sides: int = DIAL_SIDES) -> Part:
    """A vertical round post (dial, button, knob): a prism along Y, whose polygon lies in the (z, x) plane."""
    return extrude_convex(regular_polygon(radius, sides, (z, x)), y0, y1, "y")


def _box(x: tuple[float, float], y: tuple[float, float], z: tuple[float, float], radius: float = 0.001) -> Part:
    """An axis-aligned box with rounded edges seen from the front (a prism along Z)."""
    poly = rounded_rectangle(x[1] - x[0], y[1] - y[0], radius, ((x[0] + x[1]) / 2.0, (y[0] + y[1]) / 2.0), 3)
    return extrude_convex(poly, z[0], z[1], "z")


def named_camera_parts(p: CameraParams) -> dict[str, Part]:
    """The closed parts of the camera by name: body, lens, and by style grip, hump, hot_shoe, dial_<k>, ..."""
    w, h, d = p.width_m, p.height_m, p.depth_m
    parts = {"body": _box((-w / 2.0, w / 2.0), (0.0, h), (-d / 2.0, d / 2.0), p.corner_radius_m)}
    lens = revolve_profile(lens_profile(p.lens), LENS_SEGMENTS)
    lens_base = np.array([p.lens_x_m, h / 2.0 + p.lens_y_m, d / 2.0 - _SINK_M])
    parts["lens"] = lens.transformed(rotation_x(np.pi / 2.0), lens_base)

    if p.grip_width_m > 0.0:
        gw, gh = p.grip_width_m, p.grip_height_m
        grip = rounded_rectangle(gw, gh, 0.45 * gw, (-w / 2.0 + gw / 2.0, h - gh / 2.0 - 0.02 * h))
        parts["grip"] = extrude_convex(grip, d / 2.0 - _SINK_M, d / 2.0 + p.grip_depth_m, "z")
    top = h
    if p.hump_height_m > 0.0:
        parts["hump"] = _hump(p)
        top = h + p.hump_height_m
    if p.hot_shoe_m[0] > 0.0:
        sw, sd, sh = p.hot_shoe_m
        z_shoe = -0.05 * d if p.hump_height_m > 0.0 else 0.1 * d
        parts["hot_shoe"] = _box((p.lens_x_m - sw / 2.0, p.lens_x_m + sw / 2.0), (top - _SINK_M, top + sh),
                                 (z_shoe - sd / 2.0, z_shoe + sd / 2.0), 0.0008)
    for k, dial in enumerate(p.dials):
        base = dial.base_y_m
        if k == 0 and p.grip_width_m > 0.0 and p.grip_depth_m > 0.008:
            base = h - 0.02 * h  # the shutter button on the grip's top
        parts[f"dial_{k}"] = _post(dial.x_m, dial.z_m, dial.radius_m, base - _SINK_M, base + dial.height_m)
    if p.crank and len(p.dials) >= 2:
        knob = p.dials[-1]
        y0 = knob.base_y_m + knob.height_m
        arm = 1.5 * knob.radius_m
        parts["crank"] = _box((knob.x_m - 0.002, knob.x_m + 0.002), (y0 - 0.001, y0 + 0.002),
                              (knob.z_m - 0.4 * arm, knob.z_m + 0.6 * arm), 0.0005)
    if p.eyecup_m[0] > 0.0:
        ew, eh, ed = p.eyecup_m
        if p.hump_height_m > 0.0:
            ex, ey = p.lens_x_m, h + 0.45 * p.hump_height_m - eh / 2.0
        else:
            ex, ey = w / 2.0 - ew / 2.0 - 0.006, h - eh / 2.0 - 0.004
        parts["eyecup"] = _box((ex - ew / 2.0, ex + ew / 2.0), (ey - eh / 2.0, ey + eh / 2.0),
                               (-d / 2.0 - ed, -d / 2.0 + _SINK_M), 0.35 * min(ew, eh))
    if p.screen_m[0] > 0.0:
        sw, sh, st = p.screen_m
        sx, sy = 0.06 * w, 0.42 * h  # toward +X: the buttons are under the right thumb (-X)
        parts["screen"] = _box((sx - sw / 2.0, sx + sw / 2.0), (sy - sh / 2.0, sy + sh / 2.0),
                               (-d / 2.0 - st, -d / 2.0 + _SINK_M), 0.002)
    if p.window_m[0] > 0.0:
        ww, wh = p.window_m
        wx, wy = w / 2.0 - ww / 2.0 - 0.008, h - wh / 2.0 - 0.007
        parts["window"] = _box((wx - ww / 2.0, wx + ww / 2.0), (wy - wh / 2.0, wy + wh / 2.0),
                               (d / 2.0 - _SINK_M, d / 2.0 + 0.0012), 0.002)
    return parts


def _hump(p: CameraParams) -> Part:
    """The prism / viewfinder hump: a loft along Y from the top plate, narrowing and leaning forward."""
    hw, hd, hh = p.hump_width_m, p.hump_depth_m, p.hump_height_m
    x, h, taper = p.lens_x_m, p.height_m, p.hump_taper
    z_base = -0.5 * p.depth_m + 0.5 * hd + 0.02 * p.depth_m
    radius = 0.2 * min(hw, hd)
    # A prism along Y has its polygons in the (z, x) plane.
    sections = [rounded_rectangle(hd, hw, radius, (z_base, x), 3),
                rounded_rectangle(hd * (0.5 + 0.5 * taper), hw * (0.5 + 0.5 * taper), radius * 0.8,
                                  (z_base - 0.1 * hd, x), 3),
                rounded_rectangle(hd * taper, hw * taper, radius * 0.6, (z_base - 0.15 * hd, x), 3)]
    return loft_convex(sections, [h - _SINK_M, h + 0.6 * hh, h + hh], "y")


def camera_parts(p: CameraParams) -> list[Part]:
    """The camera's closed parts (named_camera_parts' values, body first)."""
    return list(named_camera_parts(p).values())
