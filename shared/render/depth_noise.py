"""A depth-sensor model for rendered z-depth: axial and lateral noise, dropouts, quantisation.

CONVENTIONS
- Depth is z-depth in metres, float32, 0 = no measurement (docs/conventions.md).
- Pixel (u, v) has its centre at integers; K follows shared/geometry/camera.py.

The model (defaults: a Kinect-v1-class structured-light sensor; the formulas and sources are
in docs/rendering.md), applied to the noise-free depth ``z`` of every pixel:

1. Incidence angle ``theta`` between the viewing ray and the surface normal, from the depth
   gradient: with ``zu, zv`` the forward differences along u and v,
   ``n = (-fx zu, -fy zv, (u - cx) zu + (v - cy) zv + z)`` is normal to the surface and
   ``cos theta = z / (|n| |q|)`` with ``q = ((u - cx)/fx, (v - cy)/fy, 1)`` along the ray.
2. Lateral noise: the pixel reads the depth of a neighbour ``(u + du, v + dv)`` with
   ``du, dv`` integer roundings of N(0, ``lateral_std_px``); no interpolation, so no
   "flying pixels" between surfaces. Pixels within the largest offset of the border read
   themselves.
3. Axial noise (Nguyen, Izadi & Lovell 2012): ``z += N(0, sigma)`` with
   ``sigma = a + b (z - z0)^2 + c / sqrt(z) * theta^2 / (pi/2 - theta)^2``, theta capped
   just below ``grazing_end_deg``.
4. Quantisation to the sensor's disparity step: ``d = fx B / z``, ``z = fx B / (round(d s) / s)``.
5. Dropouts (depth set to 0): at depth edges, where the focal-scaled gradient
   ``|(fx zu, fy zv)|`` exceeds ``sqrt(fx fy) * edge_jump_fraction * z`` (a one-pixel band on
   one side of each jump, like the shadow band of a structured-light sensor), with
   probability ``edge_dropout``; elsewhere at grazing angles, with a probability rising
   linearly from 0 at ``grazing_start_deg`` to 1 at ``grazing_end_deg``; and outside
   ``[min_range_m, max_range_m]``.

Speed (it runs on every streamed frame): one compiled pass over the image (numba, releasing
the GIL, so it can run beside the renderer). Randomness: one 64-bit key per frame from the
caller's NumPy generator; each pixel's uniforms are bits of splitmix64(key, pixel index): two
bytes for the lateral offsets, 12 bits indexing an inverse-normal-CDF table (2^12
equal-probability levels, small enough for the L1 cache), 16 bits for the dropout. The functions
of theta are tabulated over cos^2(theta) at 2^13 levels (under 0.1 degree near grazing angles).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numba
import numpy as np
from scipy.special import ndtri


@dataclass(frozen=True)
class DepthNoiseConfig:
    """Parameters of the sensor model (see the module docstring for where each enters).

    Attributes:
        axial_base_m, axial_quadratic_m, axial_reference_m, axial_angle_m: ``a, b, z0, c``
            of the axial noise sigma, metres.
        lateral_std_px: standard deviation of the lateral offset, pixels.
        baseline_m: projector-camera (or stereo) baseline B.
        subpixel_steps: disparity steps per pixel s (Kinect v1: 8).
        edge_jump_fraction: relative depth jump that marks an edge pixel.
        edge_dropout: probability that an edge pixel is missing.
        grazing_start_deg, grazing_end_deg: incidence angles where dropout starts and is certain.
        min_range_m, max_range_m: the sensor's working range.
    """

    axial_base_m: float = 0.0012
    axial_quadratic_m: float = 0.0019
    axial_reference_m: float = 0.4
    axial_angle_m: float = 0.0001
    lateral_std_px: float = 0.5
    baseline_m: float = 0.075
    subpixel_steps: float = 8.0
    edge_jump_fraction: float = 0.02
    edge_dropout: float = 0.5
    grazing_start_deg: float = 70.0
    grazing_end_deg: float = 85.0
    min_range_m: float = 0.2
    max_range_m: float = 4.0

    def __post_init__(self) -> None:
        nonneg = ("axial_base_m", "axial_quadratic_m", "axial_angle_m", "lateral_std_px",
                  "edge_jump_fraction")
        for name in nonneg:
            if getattr(self, name) < 0:
                raise ValueError(f"depth noise {name} must be >= 0, got {getattr(self, name)}")
        if self.baseline_m <= 0 or self.subpixel_steps <= 0:
            raise ValueError("depth noise baseline_m and subpixel_steps must be > 0")
        if not 0 <= self.edge_dropout <= 1:
            raise ValueError(f"depth noise edge_dropout must be a probability, got {self.edge_dropout}")
        if not 0 < self.grazing_start_deg < self.grazing_end_deg <= 90:
            raise ValueError("depth noise needs 0 < grazing_start_deg < grazing_end_deg <= 90")
        if not 0 <= self.min_range_m < self.max_range_m:
            raise ValueError("depth noise needs 0 <= min_range_m < max_range_m")


_NORMAL_LEVELS = 4096


@lru_cache(maxsize=1)
def _normal_table() -> np.ndarray:
    """(4096,) float32 standard-normal quantiles at the centres of 2^12 equal-probability bins.

    Small enough for the L1 cache: the kernel indexes it at random once per pixel.
    """
    return ndtri((np.arange(_NORMAL_LEVELS) + 0.5) / _NORMAL_LEVELS).astype(np.float32)


_ANGLE_LEVELS = 8192


@lru_cache(maxsize=8)
def _tables(config: DepthNoiseConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Lookup tables of a configuration.

    Returns:
        angle_term: (levels,) float32 ``c (theta / (pi/2 - theta))^2``, indexed by
            ``round(cos^2 theta (levels - 1))``.
        keep_graze: (levels,) float32 probability that a grazing pixel is kept, same index.
        steps: (256,) int32 lateral offset of an 8-bit uniform: 256 equal-probability bins of
            N(0, lateral_std_px), rounded to pixels.
        reach: the largest ``|du|`` (= largest ``|dv|``), pixels.
    """
    theta = np.arccos(np.sqrt(np.linspace(0.0, 1.0, _ANGLE_LEVELS)))
    start, end = np.radians(config.grazing_start_deg), np.radians(config.grazing_end_deg)
    capped = np.minimum(theta, end - 1e-3)
    angle_term = config.axial_angle_m * (capped / (np.pi / 2 - capped)) ** 2
    keep_graze = 1.0 - np.clip((theta - start) / (end - start), 0.0, 1.0)
    steps = np.rint(config.lateral_std_px * ndtri((np.arange(256) + 0.5) / 256)).astype(np.int32)
    return angle_term.astype(np.float32), keep_graze.astype(np.float32), steps, int(np.abs(steps).max())


def apply_depth_noise(depth_m: np.ndarray, K: np.ndarray, rng: np.random.Generator,
                      config: DepthNoiseConfig) -> np.ndarray:
    """The sensor's view of a noise-free depth image.

    Args:
        depth_m: (H, W) float32 z-depth in metres, 0 = no surface.
        K: (3, 3) intrinsics.
        rng: the view's generator; the same state gives the same output.
        config: the sensor model.
    Returns:
        (H, W) float32 z-depth in metres, 0 where the sensor has no measurement.
    """
    z = np.ascontiguousarray(depth_m, dtype=np.float32)
    height, width = z.shape
    angle_term, keep_graze, steps, reach = _tables(config)
    fx, fy, cx, cy = float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])
    du, dv = _ray_offsets(fx, fy, cx, cy, height, width)
    out = np.empty_like(z)
    f32 = np.float32
    # One 64-bit draw keys the frame; each pixel's three 16-bit uniforms (lateral offset, axial
    # noise, dropout) are splitmix64 of (key, pixel index): no 2.4 MB array of random bits.
    key = np.uint64(rng.integers(0, 2 ** 63, dtype=np.int64))
    _sensor_kernel(z, key, out, du, dv, f32(fx), f32(fy), _normal_table(), angle_term, keep_graze, steps,
                   reach, f32(config.axial_base_m), f32(config.axial_quadratic_m),
                   f32(config.axial_reference_m), f32(fx * config.baseline_m * config.subpixel_steps),
                   f32(fx * fy * config.edge_jump_fraction ** 2), f32(65536.0 * (1.0 - config.edge_dropout)),
                   f32(config.min_range_m), f32(config.max_range_m))
    return out


@lru_cache(maxsize=4)
def _ray_offsets(fx: float, fy: float, cx: float, cy: float, height: int, width: int
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Per column ``(u - cx, ((u - cx) / fx)^2)`` (W, 2), per row ``(v - cy, ((v - cy) / fy)^2)`` (H, 2)."""
    u = np.arange(width, dtype=np.float64) - cx
    v = np.arange(height, dtype=np.float64) - cy
    return (np.stack([u, (u / fx) ** 2], axis=1).astype(np.float32),
            np.stack([v, (v / fy) ** 2], axis=1).astype(np.float32))


@numba.njit(cache=True, nogil=True)
def _splitmix64(x):  # pragma: no cover - compiled
    """Steele, Lea & Flood's 64-bit finaliser: a statistically strong hash of a counter."""
    x = (x + np.uint64(0x9E3779B97F4A7C15))
    x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return x ^ (x >> np.uint64(31))


@numba.njit(cache=True, nogil=True, fastmath=True, error_model="numpy")
def _sensor_kernel(z, key, out, du, dv, fx, fy, normal, angle_term, keep_graze, steps, reach, a, b, z0,
                   fbs, edge_c, keep_edge, min_range, max_range):  # pragma: no cover - compiled
    """Steps 1-5 of the module docstring for every pixel, in float32."""
    height, width = z.shape
    flat = z.ravel()
    top = angle_term.shape[0] - 1
    for v in range(height):
        dv_v, b2 = dv[v, 0], dv[v, 1]
        lateral_row = reach <= v < height - reach
        for u in range(width):
            zc = z[v, u]
            zu = z[v, u + 1] - zc if u + 1 < width else np.float32(0.0)
            zv = z[v + 1, u] - zc if v + 1 < height else np.float32(0.0)
            # 1. incidence angle as cos^2 = z^2 / (|n|^2 |q|^2), and edges
            n_z = du[u, 0] * zu + dv_v * zv + zc
            gradient2 = (fx * zu) ** 2 + (fy * zv) ** 2
            zc2 = zc * zc
            q2 = du[u, 1] + b2 + np.float32(1.0)
            cos2 = zc2 / ((gradient2 + n_z * n_z) * q2 + np.float32(1e-20))
            level = min(max(int(cos2 * top + np.float32(0.5)), 0), top)
            # 2. lateral noise
            index = v * width + u
            bits = _splitmix64(key + np.uint64(index) * np.uint64(0xD1B54A32D192ED03))
            if lateral_row and reach <= u < width - reach:
                du_px = steps[bits & np.uint64(0xFF)]
                index += du_px + steps[(bits >> np.uint64(8)) & np.uint64(0xFF)] * width
            seen = flat[index]
            safe = seen if seen > 0 else np.float32(1.0)
            # 3. axial noise, 4. disparity quantisation
            sigma = a + b * (safe - z0) ** 2 + angle_term[level] / np.sqrt(safe)
            noisy = safe + sigma * normal[(bits >> np.uint64(16)) & np.uint64(0xFFF)]
            if noisy > 0:
                noisy = fbs / max(np.float32(np.rint(fbs / noisy)), np.float32(1.0))
            # 5. dropouts: edge pixels' differences span the jump, so their angle means nothing
            threshold = keep_edge if gradient2 > edge_c * zc2 else keep_graze[level] * np.float32(65536.0)
            kept = (seen > 0 and ((bits >> np.uint64(32)) & np.uint64(0xFFFF)) < threshold
                    and min_range <= noisy <= max_range)
            out[v, u] = noisy if kept else np.float32(0.0)


__all__ = ["DepthNoiseConfig", "apply_depth_noise"]
