"""Typed configuration of the FS-Net model: one frozen dataclass per part, JSON round trip, ``setup()``.

A :class:`FSNetConfig` fully determines the network's structure (widths, point counts, rotation
representation, loss weights, the category list and mean sizes the size residual is relative to).
It is saved as JSON next to every checkpoint, and ``config.setup()`` builds the network it describes.
Every length a head predicts or a loss compares is expressed in ``LossConfig.length_unit_m``.
"""

from __future__ import annotations

import dataclasses
import json
import typing
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

from shared.categories import CATEGORIES, MEAN_SIZE_M, SYMMETRIC_ABOUT_Y

if TYPE_CHECKING:
    from shared.model.fsnet import FSNet

RepresentationName = Literal["fvr", "r6d", "quaternion", "euler", "axis_angle", "matrix", "corners"]
REPRESENTATIONS: tuple[str, ...] = typing.get_args(RepresentationName)
EncoderKind = Literal["3dgc", "pointnet"]
ENCODERS: tuple[str, ...] = typing.get_args(EncoderKind)
CONFIG_FORMAT_VERSION = 1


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
    sub-term its own decoder, as in the paper's table (matrix and corners exist only joint).
    """

    name: RepresentationName = "fvr"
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
        from shared.model.fsnet import FSNet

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
        return _from_dict(cls, data)

    @classmethod
    def from_json(cls, text: str) -> FSNetConfig:
        return cls.from_dict(json.loads(text))


def validate(config: FSNetConfig) -> None:
    """Raise ``ValueError`` naming the first inconsistent field."""
    enc = config.encoder
    if enc.kind not in ENCODERS:
        raise ValueError(f"unknown encoder kind {enc.kind!r}; one of {ENCODERS}")
    if config.rotation.name not in REPRESENTATIONS:
        raise ValueError(f"unknown rotation representation {config.rotation.name!r}; one of {REPRESENTATIONS}")
    if config.rotation.decoupled and config.rotation.name in ("matrix", "corners"):
        raise ValueError(f"the {config.rotation.name} representation exists only in joint form (decoupled=False)")
    if len(config.mean_size_m) != len(config.categories):
        raise ValueError("mean_size_m needs one (x, y, z) per category")
    if not set(config.symmetric_categories) <= set(config.categories):
        raise ValueError("symmetric_categories must be among categories")
    smallest = config.num_points // enc.pool_rate**2
    if enc.neighbours >= config.num_points or smallest < 2:
        raise ValueError(f"num_points={config.num_points} is too few for k={enc.neighbours} and two poolings "
                         f"by {enc.pool_rate}")
    if not 1 <= enc.pool_neighbours <= enc.neighbours:
        raise ValueError("pool_neighbours must be in [1, neighbours]")
    if enc.neighbours > 255:
        raise ValueError("at most 255 neighbours")
    if config.head_points < 1 or config.min_object_points < 1:
        raise ValueError("head_points and min_object_points must be positive")
    if config.loss.rotation_loss not in ("mse", "smooth_l1"):
        raise ValueError(f"rotation_loss {config.loss.rotation_loss!r}: 'mse' or 'smooth_l1'")
    if config.loss.length_unit_m <= 0:
        raise ValueError("length_unit_m must be positive")


def _from_dict(cls: type, data: dict[str, Any]) -> Any:
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise ValueError(f"{cls.__name__}: unknown field(s) {sorted(unknown)}")
    kwargs = {name: _convert(hints[name], value) for name, value in data.items()}
    return cls(**kwargs)


def _convert(hint: Any, value: Any) -> Any:
    """JSON value -> the annotated type: nested dataclasses and (nested) tuples; scalars pass through."""
    if dataclasses.is_dataclass(hint):
        return _from_dict(hint, value)
    origin = typing.get_origin(hint)
    if origin is tuple:
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v) for v in value)
        return tuple(_convert(a, v) for a, v in zip(args, value, strict=True))
    return value
