"""A depth-sensor model for rendered z-depth: axial and lateral noise, dropouts, quantisation.

CONVENTIONS
- Depth is z-depth in metres, float32, 0 = no measurement (docs/conventions.md).
- Pixel (u, v) has its centre at integers; K follows shared/geometry/camera.py.

The model (defaults: a Kinect-v1-class structured-light sensor; the formulas and sources are
in docs/rendering.md), applied to the noise-free depth ``z`` of every valid pixel:

1. Incidence angle ``theta`` between the viewing ray and the surface normal, from the depth
   gradient: with ``zu, zv`` the forward differences along u and v,
   ``n = (-fx zu, -fy zv, (u - cx) zu + (v - cy) zv + z)`` is normal to the surface and
   ``cos theta = z / (|n| |q|)`` with ``q = ((u - cx)/fx, (v - cy)/fy, 1)`` along the ray.
2. Lateral noise: the pixel reads the depth of a neighbour ``(u + du, v + dv)`` with
   ``du, dv`` integer roundings of N(0, ``lateral_std_px``); no interpolation, so no
   "flying pixels" between surfaces.
3. Axial noise (Nguyen, Izadi & Lovell 2012): ``z += N(0, sigma)`` with
   ``sigma = a + b (z - z0)^2 + c / sqrt(z) * theta^2 / (pi/2 - theta)^2``.
4. Quantisation to the sensor's disparity step: ``d = fx B / z``, ``z = fx B / (round(d s) / s)``.
5. Dropouts (depth set to 0): at depth edges (a forward difference larger than
   ``edge_jump_fraction * z``: a one-pixel band on one side of each jump, like the shadow
   band of a structured-light sensor) with probability ``edge_dropout``; elsewhere at grazing
   angles, with a probability rising linearly from 0 at ``grazing_start_deg`` to 1 at
   ``grazing_end_deg``; and outside ``[min_range_m, max_range_m]``.

Gaussian draws use the inverse normal CDF at 2^16 levels (a 16-bit uniform indexes a table),
four times cheaper than NumPy's normal sampler and exact to 1/65536 in probability.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import lru_cache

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
        nonneg = ("axial_base_m", "axial_quadratic_m", "axial_angle_m", "lateral_std_px", "edge_jump_fraction")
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


@lru_cache(maxsize=1)
def _normal_table() -> np.ndarray:
    """(65536,) float32 standard-normal quantiles at the centres of 2^16 equal-probability bins."""
    return ndtri((np.arange(65536) + 0.5) / 65536).astype(np.float32)


@lru_cache(maxsize=4)
def _ray_grids(fx: float, fy: float, cx: float, cy: float, height: int, width: int
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(u - cx), (v - cy) as (1, W) and (H, 1) float32, and |q| (H, W) float32 for the intrinsics."""
    du = (np.arange(width, dtype=np.float32) - np.float32(cx))[None, :]
    dv = (np.arange(height, dtype=np.float32) - np.float32(cy))[:, None]
    q = np.sqrt((du / np.float32(fx)) ** 2 + (dv / np.float32(fy)) ** 2 + np.float32(1.0))
    return du, dv, q.astype(np.float32)


@lru_cache(maxsize=8)
def _offset_table(std_px: float, width: int) -> tuple[np.ndarray, int]:
    """(65536,) int32 map of a 16-bit uniform to a flat pixel offset ``du + dv * width``, and max |du|.

    The low and high bytes index 256 equal-probability bins of N(0, std_px) for du and dv.
    """
    steps = np.rint(np.float32(std_px) * _normal_table()[128::256]).astype(np.int32)
    bits = np.arange(65536)
    return (steps[bits & 0xFF] + steps[bits >> 8] * width).astype(np.int32), int(np.abs(steps).max())


#: The image is processed in this many horizontal bands, in parallel threads (NumPy releases
#: the GIL). Fixed, so the output never depends on the number of cores.
NOISE_BANDS = 4
_pool: ThreadPoolExecutor | None = None


def _threads() -> ThreadPoolExecutor:
    global _pool
    if _pool is None:
        _pool = ThreadPoolExecutor(max_workers=min(NOISE_BANDS, os.cpu_count() or 1),
                                   thread_name_prefix="depth-noise")
    return _pool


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
    out = np.empty_like(z)
    rows = np.linspace(0, z.shape[0], NOISE_BANDS + 1).astype(int)
    bands = [(int(r0), int(r1), band_rng) for r0, r1, band_rng in zip(rows[:-1], rows[1:], rng.spawn(NOISE_BANDS),
                                                                      strict=True)]
    for result in _threads().map(lambda band: _noise_band(z, K, config, out, *band), bands):
        del result  # map re-raises a band's exception here
    return out


def _noise_band(z: np.ndarray, K: np.ndarray, config: DepthNoiseConfig, out: np.ndarray, r0: int, r1: int,
                rng: np.random.Generator) -> None:
    """Write rows ``r0:r1`` of the noisy depth into ``out``; reads ``z`` a few rows beyond the band."""
    height, width = z.shape
    fx, fy = float(K[0, 0]), float(K[1, 1])
    du, dv, q_norm = _ray_grids(fx, fy, float(K[0, 2]), float(K[1, 2]), height, width)
    dv, q_norm = dv[r0:r1], q_norm[r0:r1]
    zc = z[r0:r1]
    one = np.float32(1.0)

    # --- 1. incidence angle and edges of the clean surface (forward differences)
    zu = np.zeros_like(zc)
    np.subtract(zc[:, 1:], zc[:, :-1], out=zu[:, :-1])
    zv = np.zeros_like(zc)
    last = min(r1, height - 1)
    np.subtract(z[r0 + 1:last + 1], z[r0:last], out=zv[:last - r0])
    n_z = du * zu + dv * zv + zc
    n_norm = np.sqrt((np.float32(fx) * zu) ** 2 + (np.float32(fy) * zv) ** 2 + n_z ** 2)
    cos_theta = zc / (n_norm * q_norm + np.float32(1e-12))
    theta = np.arccos(np.clip(cos_theta, 0.0, 1.0, out=cos_theta), out=cos_theta)
    np.minimum(theta, np.float32(np.radians(config.grazing_end_deg) - 1e-3), out=theta)
    edge = np.maximum(np.abs(zu), np.abs(zv)) > np.float32(config.edge_jump_fraction) * zc

    # --- 2. lateral noise: read a neighbour's depth (offsets only away from the image border)
    table, reach = _offset_table(config.lateral_std_px, width)
    h0 = max(r0 - reach, 0)
    halo = z[h0:min(r1 + reach, height)].ravel()
    inside = np.zeros(zc.shape, dtype=np.int32)
    inside[max(reach - r0, 0):max(min(r1, height - reach) - r0, 0), reach:width - reach] = 1
    index = np.arange((r0 - h0) * width, (r1 - h0) * width, dtype=np.int32).reshape(zc.shape)
    offsets = np.take(table, rng.integers(0, 65536, size=zc.shape, dtype=np.uint16))
    seen = np.take(halo, index + offsets * inside)

    # --- 3. axial noise
    half_pi = np.float32(np.pi / 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        sigma = (np.float32(config.axial_base_m)
                 + np.float32(config.axial_quadratic_m) * (seen - np.float32(config.axial_reference_m)) ** 2
                 + np.float32(config.axial_angle_m) / np.sqrt(seen) * (theta / (half_pi - theta)) ** 2)
        noisy = seen + sigma * np.take(_normal_table(), rng.integers(0, 65536, size=zc.shape, dtype=np.uint16))

        # --- 4. disparity quantisation
        fb = np.float32(fx * config.baseline_m)
        steps = np.float32(config.subpixel_steps)
        noisy = fb / (np.rint(fb / noisy * steps) / steps)

    # --- 5. dropouts. Edge pixels' differences span the jump, so their angle means nothing:
    # only p_edge applies there.
    graze_start, graze_end = np.radians(config.grazing_start_deg), np.radians(config.grazing_end_deg)
    p_keep = one - np.clip((theta - np.float32(graze_start)) / np.float32(graze_end - graze_start), 0.0, 1.0)
    p_keep += edge * ((one - np.float32(config.edge_dropout)) - p_keep)
    keep = ((seen > 0) & (rng.random(zc.shape, dtype=np.float32) < p_keep)
            & (noisy >= np.float32(config.min_range_m)) & (noisy <= np.float32(config.max_range_m)))
    with np.errstate(invalid="ignore"):
        np.multiply(noisy, keep, out=out[r0:r1])
    np.nan_to_num(out[r0:r1], copy=False, nan=0.0, posinf=0.0, neginf=0.0)


__all__ = ["DepthNoiseConfig", "apply_depth_noise"]
