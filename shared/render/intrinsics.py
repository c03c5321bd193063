"""Checks and scaling of render camera intrinsics (OpenCV pixel convention, docs/conventions.md)."""

from __future__ import annotations

import math

from fsnet.shared.messages import Intrinsics

#: Field-of-view limits (degrees) of a camera the scene sampler can frame sensibly.
MIN_FOV_DEG, MAX_FOV_DEG = 10.0, 150.0


def fov_deg(focal_px: float, size_px: int) -> float:
    """Full field of view (degrees) of ``size_px`` pixels at focal length ``focal_px``."""
    return math.degrees(2.0 * math.atan(size_px / (2.0 * focal_px)))


def check_render_intrinsics(intrinsics: Intrinsics) -> Intrinsics:
    """Return ``intrinsics`` if a renderer can use it, else raise ValueError naming the bad value.

    Beyond the message's own checks: the principal point must lie inside the image, both
    fields of view within [10, 150] degrees, and pixels at most 2:1 from square.
    """
    i = intrinsics
    if not (0 <= i.cx <= i.width and 0 <= i.cy <= i.height):
        raise ValueError(f"principal point (cx={i.cx}, cy={i.cy}) lies outside the "
                         f"{i.width}x{i.height} image")
    for axis, focal, size in (("x", i.fx, i.width), ("y", i.fy, i.height)):
        fov = fov_deg(focal, size)
        if not MIN_FOV_DEG <= fov <= MAX_FOV_DEG:
            raise ValueError(f"f{axis}={focal} over {size} px gives a {fov:.1f} degree field of view, "
                             f"outside [{MIN_FOV_DEG:.0f}, {MAX_FOV_DEG:.0f}]: check the units (pixels)")
    if not 0.5 <= i.fx / i.fy <= 2.0:
        raise ValueError(f"fx/fy = {i.fx / i.fy:.2f}: pixels that far from square are a typo")
    return i


def scaled_intrinsics(intrinsics: Intrinsics, width: int, height: int) -> Intrinsics:
    """The same camera at another resolution: focal lengths and principal point scale with the image.

    Pixel centres stay at integers, so ``c' = (c + 0.5) * s - 0.5``.
    """
    sx, sy = width / intrinsics.width, height / intrinsics.height
    return Intrinsics(fx=intrinsics.fx * sx, fy=intrinsics.fy * sy, cx=(intrinsics.cx + 0.5) * sx - 0.5,
                      cy=(intrinsics.cy + 0.5) * sy - 0.5, width=width, height=height)


__all__ = ["MAX_FOV_DEG", "MIN_FOV_DEG", "check_render_intrinsics", "fov_deg", "scaled_intrinsics"]
