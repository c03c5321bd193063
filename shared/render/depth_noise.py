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
   "flying pixels" between surfaces.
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

Speed (it runs on every streamed frame): Gaussian draws use the inverse normal CDF at 2^16
levels (a 16-bit uniform indexes a table), exact to 1/65536 in probability; the functions
of theta are tabulated over cos^2(theta) at 2^13 levels (under 0.1 degree near grazing);
the image is cut into horizontal bands processed by a thread pool.
"""

from __future__ import annotations

import os
import threading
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


@lru_cache(maxsize=1)
def _normal_table() -> np.ndarray:
    """(65536,) float32 standard-normal quantiles at the centres of 2^16 equal-probability bins."""
    return ndtri((np.arange(65536) + 0.5) / 65536).astype(np.float32)


@lru_cache(maxsize=4)
def _ray_grids(fx: float, fy: float, cx: float, cy: float, height: int, width: int
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(u - cx) as (1, W), (v - cy) as (H, 1), and |q|^2 (H, W), float32, for the intrinsics."""
    du = (np.arange(width, dtype=np.float32) - np.float32(cx))[None, :]
    dv = (np.arange(height, dtype=np.float32) - np.float32(cy))[:, None]
    q2 = (du / np.float32(fx)) ** 2 + (dv / np.float32(fy)) ** 2 + np.float32(1.0)
    return du, dv, q2.astype(np.float32)


_ANGLE_LEVELS = 8192


@lru_cache(maxsize=8)
def _angle_tables(config: DepthNoiseConfig) -> tuple[np.ndarray, np.ndarray]:
    """Indexed by ``round(cos^2(theta) * (levels - 1))``: the axial angle term and P(kept | theta)."""
    theta = np.arccos(np.sqrt(np.linspace(0.0, 1.0, _ANGLE_LEVELS)))
    start, end = np.radians(config.grazing_start_deg), np.radians(config.grazing_end_deg)
    capped = np.minimum(theta, end - 1e-3)
    angle_term = config.axial_angle_m * (capped / (np.pi / 2 - capped)) ** 2
    keep = 1.0 - np.clip((theta - start) / (end - start), 0.0, 1.0)
    return angle_term.astype(np.float32), keep.astype(np.float32)


@lru_cache(maxsize=8)
def _offset_table(std_px: float, width: int) -> tuple[np.ndarray, int]:
    """(65536,) int32 map of a 16-bit uniform to a flat pixel offset ``du + dv * width``, and max |du|.

    The low and high bytes index 256 equal-probability bins of N(0, std_px) for du and dv.
    """
    steps = np.rint(np.float32(std_px) * _normal_table()[128::256]).astype(np.int32)
    bits = np.arange(65536)
    return (steps[bits & 0xFF] + steps[bits >> 8] * width).astype(np.int32), int(np.abs(steps).max())


#: The image is processed in bands of this many rows, in parallel threads (NumPy releases the
#: GIL). Small enough that a band's work arrays stay in the L2 cache (~1 MB at 640 columns);
#: fixed, so the output never depends on the number of cores.
BAND_ROWS = 24
_pool: ThreadPoolExecutor | None = None
_local = threading.local()


def _threads() -> ThreadPoolExecutor:
    global _pool
    if _pool is None:
        _pool = ThreadPoolExecutor(max_workers=os.cpu_count() or 1,
                                   thread_name_prefix="depth-noise")
    return _pool


class _Buffers:
    """Work arrays of a band, one set per thread and band shape, reused for every band.

    Fresh temporaries cost a page fault per 4 KB and a trip to memory; reusing one small set
    keeps the whole computation in cache (three times faster than plain NumPy expressions).
    """

    def __init__(self, shape: tuple[int, int]):
        self.shape = shape
        f, i, b = np.float32, np.int32, bool
        self.zu, self.zv, self.nz, self.g2, self.zc2 = (np.empty(shape, f) for _ in range(5))
        self.t1, self.t2, self.t3, self.seen = (np.empty(shape, f) for _ in range(4))
        self.level, self.offsets = np.empty(shape, i), np.empty(shape, i)
        self.edge, self.valid, self.keep, self.flag = (np.empty(shape, b) for _ in range(4))


def _buffers(shape: tuple[int, int]) -> _Buffers:
    cache = getattr(_local, "buffers", None)
    if cache is None:
        cache = _local.buffers = {}
    if shape not in cache:
        cache[shape] = _Buffers(shape)
    return cache[shape]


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
    starts = range(0, z.shape[0], BAND_ROWS)
    bands = [(r0, min(r0 + BAND_ROWS, z.shape[0]), band_rng)
             for r0, band_rng in zip(starts, rng.spawn(len(starts)), strict=True)]
    for result in _threads().map(lambda band: _noise_band(z, K, config, out, *band), bands):
        del result  # map re-raises a band's exception here
    return out


def _noise_band(z: np.ndarray, K: np.ndarray, config: DepthNoiseConfig, out: np.ndarray, r0: int, r1: int,
                rng: np.random.Generator) -> None:
    """Write rows ``r0:r1`` of the noisy depth into ``out``; reads ``z`` a few rows beyond the band."""
    height, width = z.shape
    fx, fy = float(K[0, 0]), float(K[1, 1])
    du, dv, q2 = _ray_grids(fx, fy, float(K[0, 2]), float(K[1, 2]), height, width)
    dv, q2 = dv[r0:r1], q2[r0:r1]
    zc = z[r0:r1]
    w = _buffers(zc.shape)
    f32 = np.float32
    bits = rng.integers(0, 65536, size=(3, *zc.shape), dtype=np.uint16)  # lateral, axial, dropout

    # --- 1. incidence angle (as cos^2) and edges of the clean surface, from forward differences
    np.subtract(zc[:, 1:], zc[:, :-1], out=w.zu[:, :-1])
    w.zu[:, -1] = 0.0
    last = min(r1, height - 1)
    np.subtract(z[r0 + 1:last + 1], z[r0:last], out=w.zv[:last - r0])
    w.zv[last - r0:] = 0.0
    np.multiply(w.zu, du, out=w.nz)                     # n_z = (u - cx) zu + (v - cy) zv + z
    w.nz += np.multiply(w.zv, dv, out=w.t1)
    w.nz += zc
    np.square(np.multiply(w.zu, f32(fx), out=w.g2), out=w.g2)  # |(fx zu, fy zv)|^2
    w.g2 += np.square(np.multiply(w.zv, f32(fy), out=w.t1), out=w.t1)
    np.square(zc, out=w.zc2)
    cos2 = np.square(w.nz, out=w.t1)                    # cos^2 = z^2 / (|n|^2 |q|^2)
    cos2 += w.g2
    cos2 *= q2
    cos2 += f32(1e-20)
    np.divide(w.zc2, cos2, out=cos2)
    cos2 *= f32(_ANGLE_LEVELS - 1)
    cos2 += f32(0.5)
    np.copyto(w.level, cos2, casting="unsafe")
    angle_term, keep_graze = _angle_tables(config)
    np.greater(w.g2, np.multiply(w.zc2, f32(fx * fy * config.edge_jump_fraction ** 2), out=w.t1), out=w.edge)

    # --- 2. lateral noise: read a neighbour's depth (offsets only away from the image border)
    table, reach = _offset_table(config.lateral_std_px, width)
    h0 = max(r0 - reach, 0)
    halo = z[h0:min(r1 + reach, height)].ravel()
    np.take(table, bits[0], out=w.offsets)
    w.offsets[:max(reach - r0, 0)] = 0
    w.offsets[max(min(r1, height - reach) - r0, 0):] = 0
    w.offsets[:, :reach] = 0
    w.offsets[:, width - reach:] = 0
    w.offsets += _flat_index(r0 - h0, zc.shape)
    np.take(halo, w.offsets, out=w.seen)
    np.greater(w.seen, 0.0, out=w.valid)
    w.seen += np.logical_not(w.valid, out=w.flag)       # 1 m where nothing is seen: masked at the end

    # --- 3. axial noise: sigma = a + b (z - z0)^2 + angle_term(theta) / sqrt(z)
    sigma = np.square(np.subtract(w.seen, f32(config.axial_reference_m), out=w.t1), out=w.t1)
    sigma *= f32(config.axial_quadratic_m)
    sigma += f32(config.axial_base_m)
    angle = np.take(angle_term, w.level, mode="clip", out=w.t2)
    sigma += np.divide(angle, np.sqrt(w.seen, out=w.t3), out=w.t2)
    noisy = np.take(_normal_table(), bits[1], out=w.t2)
    noisy *= sigma
    noisy += w.seen

    # --- 4. disparity quantisation: z = fx B s / round(fx B s / z)
    fbs = f32(fx * config.baseline_m * config.subpixel_steps)
    np.divide(fbs, noisy, out=noisy)
    np.maximum(np.rint(noisy, out=noisy), f32(1.0), out=noisy)
    np.divide(fbs, noisy, out=noisy)

    # --- 5. dropouts. Edge pixels' differences span the jump, so their angle means nothing:
    # only P(edge dropout) applies there.
    p_keep = np.take(keep_graze, w.level, mode="clip", out=w.t1)
    p_keep += np.multiply(np.subtract(f32(1.0 - config.edge_dropout), p_keep, out=w.t3), w.edge, out=w.t3)
    p_keep *= f32(65536.0)
    np.less(bits[2], p_keep, out=w.keep)
    w.keep &= w.valid
    w.keep &= np.greater_equal(noisy, f32(config.min_range_m), out=w.flag)
    w.keep &= np.less_equal(noisy, f32(config.max_range_m), out=w.flag)
    np.multiply(noisy, w.keep, out=out[r0:r1])


@lru_cache(maxsize=16)
def _flat_index(first_row: int, shape: tuple[int, int]) -> np.ndarray:
    """Flat index of every pixel of a band whose first row is row ``first_row`` of its halo."""
    return np.arange(first_row * shape[1], (first_row + shape[0]) * shape[1], dtype=np.int32).reshape(shape)


__all__ = ["DepthNoiseConfig", "apply_depth_noise"]
