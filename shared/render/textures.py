"""Procedural table textures (NumPy): wood grain, tiles, speckled stone, woven cloth.

Each texture is a (T, T, 3) uint8 sRGB image that tiles seamlessly only approximately;
tiling seams are hidden by the random tint and lighting and do not affect any label.
"""

from __future__ import annotations

import numpy as np

TEXTURE_KINDS = ("wood", "tiles", "stone", "cloth")


def _smooth_noise(rng: np.random.Generator, size: int, cells: int) -> np.ndarray:
    """(size, size) float32 value noise in [0, 1]: a coarse random grid, bilinearly upsampled."""
    grid = rng.random((cells + 1, cells + 1), dtype=np.float32)
    t = np.linspace(0.0, cells, size, endpoint=False, dtype=np.float32)
    i = t.astype(np.int64)
    f = (t - i)[:, None]
    rows = grid[i] * (1 - f) + grid[i + 1] * f  # (size, cells + 1)
    g = (t - i)[None, :]
    return rows[:, i] * (1 - g) + rows[:, i + 1] * g


def _two_tone(weight: np.ndarray, dark: np.ndarray, light: np.ndarray) -> np.ndarray:
    w = np.clip(weight, 0.0, 1.0)[..., None]
    return (dark * (1 - w) + light * w).astype(np.float32)


def table_texture(rng: np.random.Generator, size: int = 128) -> np.ndarray:
    """A random table texture, (size, size, 3) uint8."""
    kind = TEXTURE_KINDS[rng.integers(len(TEXTURE_KINDS))]
    base = rng.uniform(0.15, 0.95, 3).astype(np.float32)
    dark = base * rng.uniform(0.55, 0.85)
    v, u = np.mgrid[0:size, 0:size].astype(np.float32) / size
    if kind == "wood":
        warp = _smooth_noise(rng, size, 4) * rng.uniform(2.0, 6.0)
        rings = 0.5 + 0.5 * np.sin(2 * np.pi * (u * rng.uniform(4.0, 12.0) + warp))
        img = _two_tone(0.3 + 0.7 * rings ** 2, dark, base)
    elif kind == "tiles":
        n = int(rng.integers(2, 6))
        checker = ((np.floor(u * n) + np.floor(v * n)) % 2).astype(np.float32)
        grout = (np.minimum((u * n) % 1.0, (v * n) % 1.0) < 0.04).astype(np.float32)
        img = _two_tone(checker * rng.uniform(0.3, 1.0), dark, base) * (1 - 0.5 * grout[..., None])
    elif kind == "stone":
        img = _two_tone(0.6 * _smooth_noise(rng, size, 8) + 0.4 * rng.random((size, size), dtype=np.float32),
                        dark, base)
    else:  # cloth: a fine weave
        weave = 0.5 + 0.25 * (np.sin(2 * np.pi * u * size / 4) + np.sin(2 * np.pi * v * size / 4))
        img = _two_tone(weave * (0.7 + 0.3 * _smooth_noise(rng, size, 6)), dark, base)
    return (np.clip(img, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


__all__ = ["TEXTURE_KINDS", "table_texture"]
