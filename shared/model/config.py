"""Typed configuration of the FS-Net model: one frozen dataclass per part, JSON round trip, ``setup()``.

A :class:`FSNetConfig` fully determines the network's structure (widths, point counts, rotation
representation, loss weights, the category list and mean sizes the size residual is relative to).
It is saved as JSON next to every checkpoint, and ``config.setup()`` builds the network it describes.
Every length a head predicts or a loss compares is expressed in ``LossConfig.length_unit_m``.

A ``model.json`` is untrusted input (it arrives with model announcements, and from files), so
:meth:`FSNetConfig.from_dict` checks every value's JSON type against its field, and every count and
width is declared with its range (:func:`fsnet.shared.config.bounded`, checked on construction)
within the ``MAX_*`` bounds below: generous multiples of the paper preset, so no network this code
trains is near them. Rules between fields (layer counts, categories, the point count against the
graph) are each class's own ``__post_init__``. The size of the network as a whole has its own
limit, checked before anything is allocated (shared/model/checkpoint.py).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal, Self

from fsnet.shared.categories import CATEGORIES, MEAN_SIZE_M, SYMMETRIC_ABOUT_Y
from fsnet.shared.config import Config, bounded
from fsnet.shared.model.representations import representation_class

if TYPE_CHECKING:
    from fsnet.shared.model.fsnet import FSNet

EncoderKind = Literal["3dgc", "pointnet"]
CONFIG_FORMAT_VERSION = 1

MAX_POINTS = 16384  # n_points, head_points, min_segmented_points: 16x the paper's 1028
MAX_WIDTH = 4096  # every channel width: 4x the paper's widest layer (1024)
MAX_LAYERS = 8  # layers of each head: the paper's have at most 3
MAX_SUPPORTS = 64  # 3DGC support directions S: the paper uses 7
MAX_POOL_RATE = 16  # the paper pools by 4
MAX_CATEGORIES = 64  # the project has 6
MAX_NAME_CHARS = 64  # the preset and each category name (they appear in responses, logs and metrics)
MAX_SEED = 2**63 - 1
MAX_NEIGHBOURS = 255


@dataclass(frozen=True)
class EncoderConfig(Config):
    """3DGC encoder: surface conv, conv, pool, conv, conv, pool, conv (the FS-Net / GPV stack).

    ``kind="pointnet"`` swaps it for a plain PointNet of the same widths (the ablation's "w/o 3DGC"):
    five per-point layers, no neighbourhoods and no pooling; the graph fields are then unused.
    """

    kind: EncoderKind = "3dgc"
    surface_channels: int = bounded(128, ge=1, le=MAX_WIDTH)
    channels: tuple[int, int, int, int] = bounded((128, 256, 256, 512), ge=1, le=MAX_WIDTH)
    supports: int = bounded(7, ge=1, le=MAX_SUPPORTS)  # S support directions per output channel
    # k; after each pooling k = min(k, N_level // 8), as in the public code
    neighbours: int = bounded(10, ge=1, le=MAX_NEIGHBOURS)
    pool_rate: int = bounded(4, ge=1, le=MAX_POOL_RATE)
    # a pooled point takes the max over this many nearest points other than itself ...
    pool_neighbours: int = bounded(4, ge=1, le=MAX_NEIGHBOURS)
    # ... and over the point itself (True: the shipped model's rule; False: the public code's, docs/model.md)
    pool_includes_self: bool = True

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.pool_neighbours > self.neighbours:
            raise ValueError(f"EncoderConfig.pool_neighbours must be in [1, neighbours={self.neighbours}], "
                             f"got {self.pool_neighbours}")


@dataclass(frozen=True)
class HeadsConfig(Config):
    """Widths of the heads; every per-point layer is a 1x1 convolution written as a Linear.

    Each ``*_channels`` field lists one width per layer: 1 to :data:`MAX_LAYERS` layers.
    """

    seg_channels: tuple[int, ...] = bounded((512, 512), ge=1, le=MAX_WIDTH)
    rec_channels: tuple[int, ...] = bounded((512, 512), ge=1, le=MAX_WIDTH)
    # per point (BN, ReLU), then max over points
    rot_point_channels: tuple[int, ...] = bounded((1024, 256), ge=1, le=MAX_WIDTH)
    rot_global_channels: tuple[int, ...] = bounded((256,), ge=1, le=MAX_WIDTH)
    residual_point_channels: tuple[int, ...] = bounded((128, 256, 512), ge=1, le=MAX_WIDTH)
    residual_global_channels: tuple[int, ...] = bounded((256, 128), ge=1, le=MAX_WIDTH)
    dropout: float = bounded(0.2, ge=0, lt=1)  # before the last layer of the rotation and residual heads (FS-Net)
    # False: no residual PointNet; translation = mean of the segmented points, size = the category mean
    # (the paper's "w/o residual" ablation).
    residual: bool = True

    def __post_init__(self) -> None:
        super().__post_init__()
        for f in dataclasses.fields(self):
            if f.name.endswith("_channels") and not 1 <= len(getattr(self, f.name)) <= MAX_LAYERS:
                raise ValueError(f"HeadsConfig.{f.name} must have 1 to {MAX_LAYERS} layers, "
                                 f"got {len(getattr(self, f.name))}")


@dataclass(frozen=True)
class RotationConfig(Config):
    """Rotation representation and its parameters (docs/model.md gives the equations).

    ``fvr``: the flexible vector-based rotation: the green vector ``L_g R Q e_y`` and the red vector
    ``L_r R Q e_x`` with ``Q = Rx(theta_r) Ry(theta_g)``, each predicted as a start and an end point.
    ``r6d`` is FVR's special case (fixed zero start points, theta = 0, L = 1). ``decoupled`` gives each
    sub-term its own decoder, as in the paper's table. ``name`` is one of
    :data:`fsnet.shared.model.representations.REPRESENTATIONS`, whose classes say which forms exist.
    """

    name: str = "fvr"
    decoupled: bool = True
    theta_r_deg: float = 0.0  # green vector's rotation about the red vector (any finite angle)
    theta_g_deg: float = 0.0  # red vector's rotation about the green vector
    length_g: float = bounded(1.0, gt=0)
    length_r: float = bounded(1.0, gt=0)
    corner_half_extent: float = bounded(1.0, gt=0)  # ``corners``: the cube [-h, h]^3


@dataclass(frozen=True)
class LossConfig(Config):
    """Loss weights (``total = sum weight * term``) and how each term is computed."""

    seg: float = bounded(1.0, ge=0)
    rec: float = bounded(0.025, ge=0)
    rot: float = bounded(3.0, ge=0)
    trans: float = bounded(0.1, ge=0)
    size: float = bounded(0.1, ge=0)
    rotation_loss: Literal["mse", "smooth_l1"] = "mse"
    smooth_l1_beta: float = bounded(1.0, ge=0)
    length_unit_m: float = bounded(0.01, gt=0)  # residuals and reconstruction are predicted and compared in cm


def _default_mean_sizes() -> tuple[tuple[float, float, float], ...]:
    return tuple(tuple(MEAN_SIZE_M[c]) for c in CATEGORIES)  # type: ignore[misc]


@dataclass(frozen=True)
class FSNetConfig(Config):
    """The whole network. ``preset`` names the configuration a checkpoint was trained with.

    ``n_points`` is the crop's ``CropConfig.n_points``; files saved before the renames say
    ``num_points`` and ``min_object_points``, which :meth:`from_dict` still reads.
    """

    preset: str = "paper"
    n_points: int = bounded(1028, ge=1, le=MAX_POINTS, former="num_points")  # points per object crop
    # segmented points resampled for the rotation, reconstruction and residual heads
    head_points: int = bounded(512, ge=1, le=MAX_POINTS)
    # fewer segmented (object-marked) points than this: the heads fall back to the most object-like points
    min_segmented_points: int = bounded(16, ge=1, le=MAX_POINTS, former="min_object_points")
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    heads: HeadsConfig = field(default_factory=HeadsConfig)
    rotation: RotationConfig = field(default_factory=RotationConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    categories: tuple[str, ...] = CATEGORIES
    mean_size_m: tuple[tuple[float, float, float], ...] = field(default_factory=_default_mean_sizes)
    symmetric_categories: tuple[str, ...] = tuple(c for c in CATEGORIES if c in SYMMETRIC_ABOUT_Y)
    # seeds point selection and pooling in eval mode: the same input, the same output
    eval_seed: int = bounded(0, ge=0, le=MAX_SEED)

    def __post_init__(self) -> None:
        """The rules between fields; each field's own range the base has checked."""
        super().__post_init__()
        representation_class(self.rotation)
        self._check_names()
        if len(self.mean_size_m) != len(self.categories):
            raise ValueError("mean_size_m needs one (x, y, z) per category")
        if not all(math.isfinite(v) and v > 0 for size in self.mean_size_m for v in size):
            raise ValueError("mean_size_m: every extent must be a positive finite number of metres")
        if not set(self.symmetric_categories) <= set(self.categories):
            raise ValueError("symmetric_categories must be among categories")
        enc = self.encoder
        if enc.neighbours >= self.n_points or self.n_points // enc.pool_rate**2 < 2:
            raise ValueError(f"FSNetConfig.n_points={self.n_points} is too few for encoder.neighbours="
                             f"{enc.neighbours} and two poolings by {enc.pool_rate}")

    def _check_names(self) -> None:
        if not 1 <= len(self.preset) <= MAX_NAME_CHARS:
            raise ValueError(f"preset must have 1 to {MAX_NAME_CHARS} characters, got {len(self.preset)}")
        if not 1 <= len(self.categories) <= MAX_CATEGORIES:
            raise ValueError(f"categories: 1 to {MAX_CATEGORIES} needed, got {len(self.categories)}")
        if len(set(self.categories)) != len(self.categories):
            raise ValueError(f"categories must be distinct, got {self.categories}")
        if not all(1 <= len(c) <= MAX_NAME_CHARS for c in self.categories):
            raise ValueError(f"categories: every name must have 1 to {MAX_NAME_CHARS} characters")

    def setup(self, impl: Literal["fast", "reference"] = "fast") -> FSNet:
        """Build the network this config describes (``reference``: the eager baseline, same weights)."""
        from fsnet.shared.model.fsnet import FSNet

        return FSNet(self, impl=impl)

    def to_dict(self) -> dict[str, Any]:
        return {"format_version": CONFIG_FORMAT_VERSION, **super().to_dict()}

    @classmethod
    def from_dict(cls, data: Any) -> Self:
        """The config a model.json's ``config`` object describes (``format_version`` must be this code's)."""
        if not isinstance(data, dict):
            raise ValueError(f"FSNetConfig: expected a JSON object, got {type(data).__name__}")
        data = dict(data)
        version = data.pop("format_version", None)
        if version != CONFIG_FORMAT_VERSION:
            raise ValueError(f"model config format_version {version!r}, this code reads {CONFIG_FORMAT_VERSION}")
        return super().from_dict(data)
