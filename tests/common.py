"""Test helpers shared by the whole suite."""

from __future__ import annotations

import numpy as np


def assert_close(actual: object, expected: object, atol: float = 1e-9, rtol: float = 0.0, what: str = "") -> None:
    """Shape-checked ``allclose`` that reports the largest difference."""
    a = np.asarray(actual, dtype=np.float64)
    e = np.asarray(expected, dtype=np.float64)
    assert a.shape == e.shape, f"{what} shape {a.shape} != {e.shape}"
    diff = np.abs(a - e)
    tol = atol + rtol * np.abs(e)
    assert np.all(diff <= tol), f"{what} max |diff| = {diff.max():.3e} (atol={atol}, rtol={rtol})"
