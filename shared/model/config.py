"""Typed configuration of the FS-Net model: one frozen dataclass per part, JSON round trip, ``setup()``.

A :class:`FSNetConfig` fully determines the network's structure (widths, point counts, rotation
representation, loss weights, the category list and mean sizes the size residual is relative to).
It is saved as JSON next to every checkpoint, and ``config.setup()`` builds the network it describes.
Every length a head predicts or a loss compares is expressed in ``LossConfig.length_unit_m``.

A ``model.json`` is untrusted input (it arrives with model announcements, and from files), so
:meth:`FSNetConfig.from_dict` checks every value's JSON type against its field, and
:func:`validate` keeps every count and width within the ``MAX_*`` bounds below: generous multiples
of the paper preset, so no network this code trains is near them. The size of the network as a
whole has its own limit, checked before anything is allocated (shared/model/checkpoint.py).
"""

from __future__ import annotations

import dataclasses
import json
import math
import typing
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

from fsnet.shared.categories import CATEGORIES, MEAN_SIZE_M, SYMMETRIC_ABOUT_Y
from fsnet.shared.config import from_dict
from fsnet.shared.model.representations import representation_class

if TYPE_CHECKING:
    from fsnet.shared.model.fsnet import FSNet

EncoderKind = Literal["3dgc", "pointnet"]
ENCODERS: tuple[str, ...] = typing.get_args(EncoderKind)
CONFIG_FORMAT_VERSION = 1

MAX_POINTS = 16384  # num_points, head_points, min_object_points: 16x the paper's 1028
MAX_WIDTH = 4096  # every channel width: 4x the paper's widest layer (1024)
MAX_LAYERS = 8  # layers of each head: the paper's have at most 3
MAX_SUPPORTS = 64  # 3DGC support directions S: the paper uses 7
MAX_POOL_RATE = 16  # the paper pools by 4
MAX_CATEGORIES = 64  # the project has 6
MAX_NAME_CHARS = 64  # the preset and each category name (they appear in responses, logs and metrics)
MAX_SEED = 2**63 - 1


@dataclass(frozen=True)
class EncoderConfig:
    """3DGC encoder: surface conv, conv, pool, conv, conv, pool, conv (the FS-Net / GPV stack).

    ``kind="pointnet"`` swaps it for a plain PointNet of the same widths (the ablation's "w/o 3DGC"):
    five per-point layers, no neighbourhoods and no pooling; the graph fields are then unused.
    """

    kind: EncoderKind = "3dgc"
    surface_channels: int = 128
    channels: tuple[int, int, int, int] = (128, 256, 256, 512)
    supports: int = 7  # S support directions per output channel
    neighbours: int = 10  # k; after each pooling k = min(k, N_level // 8), as in the public code
    pool_rate: int = 4
    pool_neighbours: int = 4  # a pooled point takes the max over itself and this many nearest points


@dataclass(frozen=True)
class HeadsConfig:
    """Widths of the heads; every per-point layer is a 1x1 convolution written as a Linear."""

    seg_channels: tuple[int, ...] = (512, 512)
    rec_channels: tuple[int, ...] = (512, 512)
    rot_point_channels: tuple[int, ...] = (1024, 256)  # per point (BN, ReLU), then max over points
    rot_global_channels: tuple[int, ...] = (256,)
    residual_point_channels: tuple[int, ...] = (128, 256, 512)
    residual_global_channels: tuple[int, ...] = (256, 128)
    dropout: float = 0.2  # before the last layer of the rotation and residual heads (FS-Net)
    # False: no residual PointNet; translation = mean of the segmented points, size = the category mean
    # (the paper's "w/o residual" ablation).
    residual: bool = True


@dataclass(frozen=True)
class RotationConfig:
    """Rotation representation and its parameters (docs/model.md gives the equations).

    ``fvr``: the flexible vector-based rotation: the green vector ``L_g R Q e_y`` and the red vector
    ``L_r R Q e_x`` with ``Q = Rx(theta_r) Ry(theta_g)``, each predicted as a start and an end point.
    ``r6d`` is FVR's special case (fixed zero start points, theta = 0, L = 1). ``decoupled`` gives each
    sub-term its own decoder, as in the paper's table. ``name`` is one of
    :data:`fsnet.shared.model.representations.REPRESENTATIONS`, whose classes say which forms exist.
    """

    name: str = "fvr"
    decoupled: bool = True
    theta_r_deg: float = 0.0  # green vector's rotation about the red vector
    theta_g_deg: float = 0.0  # red vector's rotation about the green vector
    length_g: float = 1.0
    length_r: float = 1.0
    corner_half_extent: float = 1.0  # ``corners``: the cube [-h, h]^3


@dataclass(frozen=True)
class LossConfig:
    """Loss weights (``total = sum weight * term``) and how each term is computed."""

    seg: float = 1.0
    rec: float = 0.025
    rot: float = 3.0
    trans: float = 0.1
    size: float = 0.1
    rotation_loss: Literal["mse", "smooth_l1"] = "mse"
    smooth_l1_beta: float = 1.0
    length_unit_m: float = 0.01  # residuals and reconstruction are predicted and compared in cm


def _default_mean_sizes() -> tuple[tuple[float, float, float], ...]:
    return tuple(tuple(MEAN_SIZE_M[c]) for c in CATEGORIES)  # type: ignore[misc]


@dataclass(frozen=True)
class FSNetConfig:
    """The whole network. ``preset`` names the configuration a checkpoint was trained with."""

    preset: str = "paper"
    num_points: int = 1028  # points per object crop the data path samples
    head_points: int = 512  # segmented points resampled for the rotation, reconstruction, residual heads
    min_object_points: int = 16  # fewer marked object points: fall back to the most object-like points
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    heads: HeadsConfig = field(default_factory=HeadsConfig)
    rotation: RotationConfig = field(default_factory=RotationConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    categories: tuple[str, ...] = CATEGORIES
    mean_size_m: tuple[tuple[float, float, float], ...] = field(default_factory=_default_mean_sizes)
    symmetric_categories: tuple[str, ...] = tuple(c for c in CATEGORIES if c in SYMMETRIC_ABOUT_Y)
    eval_seed: int = 0  # seeds point selection and pooling in eval mode: the same input, the same output

    def __post_init__(self) -> None:
        validate(self)

    def setup(self, impl: Literal["fast", "reference"] = "fast") -> FSNet:
        """Build the network this config describes (``reference``: the eager baseline, same weights)."""
        from fsnet.shared.model.fsnet import FSNet

        return FSNet(self, impl=impl)

    def to_dict(self) -> dict[str, Any]:
        return {"format_version": CONFIG_FORMAT_VERSION, **dataclasses.asdict(self)}

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> FSNetConfig:
        data = dict(data)
        version = data.pop("format_version", None)
        if version != CONFIG_FORMAT_VERSION:
            raise ValueError(f"model config format_version {version!r}, this code reads {CONFIG_FORMAT_VERSION}")
        return from_dict(cls, data)

    @classmethod
    def from_json(cls, text: str) -> FSNetConfig:
        return cls.from_dict(json.loads(text))


def validate(config: FSNetConfig) -> None:
    """Raise ``ValueError`` naming the first inconsistent or out-of-bounds field."""
    enc = config.encoder
    if enc.kind not in ENCODERS:
        raise ValueError(f"unknown encoder kind {enc.kind!r}; one of {ENCODERS}")
    representation_class(config.rotation)
    _check_names(config)
    if len(config.mean_size_m) != len(config.categories):
        raise ValueError("mean_size_m needs one (x, y, z) per category")
    if not all(math.isfinite(v) and v > 0 for size in config.mean_size_m for v in size):
        raise ValueError("mean_size_m: every extent must be a positive finite number of metres")
    if not set(config.symmetric_categories) <= set(config.categories):
        raise ValueError("symmetric_categories must be among categories")
    _check_counts(config)
    smallest = config.num_points // enc.pool_rate**2
    if enc.neighbours >= config.num_points or smallest < 2:
        raise ValueError(f"num_points={config.num_points} is too few for k={enc.neighbours} and two poolings "
                         f"by {enc.pool_rate}")
    if not 1 <= enc.pool_neighbours <= enc.neighbours:
        raise ValueError("pool_neighbours must be in [1, neighbours]")
    if config.loss.rotation_loss not in ("mse", "smooth_l1"):
        raise ValueError(f"rotation_loss {config.loss.rotation_loss!r}: 'mse' or 'smooth_l1'")
    _check_reals(config)


def _check_names(config: FSNetConfig) -> None:
    if not 1 <= len(config.preset) <= MAX_NAME_CHARS:
        raise ValueError(f"preset must have 1 to {MAX_NAME_CHARS} characters, got {len(config.preset)}")
    if not 1 <= len(config.categories) <= MAX_CATEGORIES:
        raise ValueError(f"categories: 1 to {MAX_CATEGORIES} needed, got {len(config.categories)}")
    if len(set(config.categories)) != len(config.categories):
        raise ValueError(f"categories must be distinct, got {config.categories}")
    if not all(1 <= len(c) <= MAX_NAME_CHARS for c in config.categories):
        raise ValueError(f"categories: every name must have 1 to {MAX_NAME_CHARS} characters")


def _in_range(name: str, value: int, low: int, high: int) -> None:
    if not low <= value <= high:
        raise ValueError(f"{name} must be in [{low}, {high}], got {value}")


def _check_counts(config: FSNetConfig) -> None:
    """Every point count, width, layer count and graph parameter within its ``MAX_*`` bound."""
    enc, heads = config.encoder, config.heads
    for name in ("num_points", "head_points", "min_object_points"):
        _in_range(name, getattr(config, name), 1, MAX_POINTS)
    _in_range("encoder.surface_channels", enc.surface_channels, 1, MAX_WIDTH)
    for i, width in enumerate(enc.channels):
        _in_range(f"encoder.channels[{i}]", width, 1, MAX_WIDTH)
    _in_range("encoder.supports", enc.supports, 1, MAX_SUPPORTS)
    _in_range("encoder.neighbours", enc.neighbours, 1, 255)
    _in_range("encoder.pool_rate", enc.pool_rate, 1, MAX_POOL_RATE)
    for f in dataclasses.fields(heads):
        if f.name.endswith("_channels"):
            widths = getattr(heads, f.name)
            _in_range(f"heads.{f.name} (layers)", len(widths), 1, MAX_LAYERS)
            for i, width in enumerate(widths):
                _in_range(f"heads.{f.name}[{i}]", width, 1, MAX_WIDTH)
    _in_range("eval_seed", config.eval_seed, 0, MAX_SEED)


def _check_reals(config: FSNetConfig) -> None:
    """Every real-valued field finite, and within the range its meaning allows."""
    rot, loss = config.rotation, config.loss
    angles = {"rotation.theta_r_deg": rot.theta_r_deg, "rotation.theta_g_deg": rot.theta_g_deg}
    non_negative = {f"loss.{name}": getattr(loss, name) for name in ("seg", "rec", "rot", "trans", "size",
                                                                     "smooth_l1_beta")}
    positive = {"rotation.length_g": rot.length_g, "rotation.length_r": rot.length_r,
                "rotation.corner_half_extent": rot.corner_half_extent, "loss.length_unit_m": loss.length_unit_m}
    for name, value in {**angles, **non_negative, **positive, "heads.dropout": config.heads.dropout}.items():
        if not math.isfinite(value):
            raise ValueError(f"{name} must be finite, got {value}")
    for name, value in non_negative.items():
        if value < 0:
            raise ValueError(f"{name} must be >= 0, got {value}")
    for name, value in positive.items():
        if value <= 0:
            raise ValueError(f"{name} must be positive, got {value}")
    if not 0 <= config.heads.dropout < 1:
        raise ValueError(f"heads.dropout must be in [0, 1), got {config.heads.dropout}")
