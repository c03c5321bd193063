"""Named model presets: ``paper`` (the published widths and point count) and ``cpu`` (same design, smaller).

``cpu`` was sized by measurement on a 2-core CPU (docs/model.md has the figures): it has to train
at >= 20 samples/s at batch 32 and infer in <= 15 ms per object at batch 1.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

from fsnet.shared.model.config import EncoderConfig, FSNetConfig, HeadsConfig


def paper_config() -> FSNetConfig:
    """The FS-Net / GPV-Pose widths: 3DGC 128-128-256-256-512, S = 7, k = 10, 1028 points."""
    return FSNetConfig(preset="paper")


def cpu_config() -> FSNetConfig:
    """The same network at a quarter of the paper's widths (half in the residual PointNet), half the points.

    Chosen by measurement (docs/model.md, "Choosing the cpu preset"): on a 2-core CPU training is
    bound by the samples it sees, so the fastest candidate that keeps the design; it has a 5x margin
    on the training target and a 2x margin on the latency target.
    """
    return FSNetConfig(
        preset="cpu",
        n_points=512,
        head_points=256,
        encoder=EncoderConfig(surface_channels=32, channels=(32, 64, 64, 128)),
        heads=HeadsConfig(seg_channels=(128, 128), rec_channels=(128, 128), rot_point_channels=(256, 64),
                          rot_global_channels=(64,), residual_point_channels=(64, 128, 256),
                          residual_global_channels=(128, 64)),
    )


PRESETS: dict[str, Callable[[], FSNetConfig]] = {"paper": paper_config, "cpu": cpu_config}


def preset_config(name: str, **overrides: object) -> FSNetConfig:
    """The preset called ``name``, with top-level fields replaced (e.g. ``rotation=RotationConfig(...)``)."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; one of {sorted(PRESETS)}")
    return dataclasses.replace(PRESETS[name](), **overrides)
