"""``fsnet render`` and ``fsnet dataset`` (implemented by the render service issue)."""

from __future__ import annotations

import typer

from services.errors import fail


def render() -> None:
    """Stream rendered RGB-D frames with labels on fsnet/frames/<source> over zenoh."""
    raise fail("fsnet render is not built yet (issue #3)", code=3)


def dataset() -> None:
    """Write a BOP-format dataset of rendered frames."""
    raise fail("fsnet dataset is not built yet (issue #3)", code=3)


def bench_render() -> None:
    """Service render path vs a bare pyrender loop over the same scenes."""
    raise fail("fsnet bench render is not built yet (issue #3)", code=3)


__all__ = ["bench_render", "dataset", "render", "typer"]
