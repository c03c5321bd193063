"""Rotation representations behind one interface: what the rotation decoders regress, and back.

CONVENTIONS
- ``R`` is R_cam_from_obj, ``(B, 3, 3)``, in the conventions of docs/conventions.md.
- A representation's raw prediction is ``(B, D)``; ``groups`` splits D into the sub-terms that get
  their own decoder in the decoupled form (one group of D in the joint form).
- ``encode`` returns the regression target and a ``(B, D)`` mask of the entries that are defined:
  for an object symmetric about Y the red vector (and every other quantity that depends on the
  rotation about Y) is undefined. Vector representations mask those entries; the others regress the
  canonical member of the symmetry class (``symmetric_canonical_rotation``), which is defined.
- ``decode`` recovers a proper rotation from any raw prediction (noisy, unnormalised, non-orthogonal
  vectors); categories symmetric about Y use the green vector only.
- :data:`REPRESENTATIONS` is the registry: a class decorated with :func:`register_representation` is
  buildable by its ``name`` from any config (model.json included), and every list of representations
  (config validation, the tests, the rotation study) walks it. docs/model.md says how to add one.
- FVR canonical vectors (object frame): ``a_g = L_g Q e_y``, ``a_r = L_r Q e_x`` with
  ``Q = Rx(theta_r) Ry(theta_g)`` (docs/model.md derives this from the paper's definition). Their
  camera-frame images ``R a_g`` and ``R a_r`` are the green and red vectors.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import TYPE_CHECKING

import torch
import torch.nn.functional as F

from fsnet.shared.model.rotation_ops import (
    axis_angle_to_matrix,
    euler_zyx_to_matrix,
    matrix_to_axis_angle,
    matrix_to_euler_zyx,
    matrix_to_quaternion_xyzw,
    matrix_to_rotation_6d,
    nearest_rotation,
    procrustes_rotation,
    quaternion_xyzw_to_matrix,
    rotation_from_y_axis,
    symmetric_canonical_rotation,
)

if TYPE_CHECKING:
    from fsnet.shared.model.config import RotationConfig

_EPS = 1e-12


class RotationRepresentation(ABC):
    """One rotation representation. ``symmetric_category`` is (n_categories,) bool, in category order.

    ``joint_groups`` and ``decoupled_groups`` split the raw prediction into the parts that get their own
    decoder; ``decoupled_groups = None``: the representation exists only in joint form.
    """

    name: str  # in model.json (``rotation.name``)
    label: str  # in tables and figures
    joint_groups: tuple[int, ...]
    decoupled_groups: tuple[int, ...] | None

    def __init__(self, config: RotationConfig, symmetric_category: torch.Tensor) -> None:
        self.config = config
        self.symmetric_category = symmetric_category.bool().cpu()

    @property
    def groups(self) -> tuple[int, ...]:
        return self.decoupled_groups if self.config.decoupled and self.decoupled_groups else self.joint_groups

    @property
    def dim(self) -> int:
        return sum(self.groups)

    def category_symmetric(self, category: torch.Tensor) -> torch.Tensor:
        """(B,) int64 category indices -> (B,) bool: symmetric about Y by category."""
        return self.symmetric_category.to(category.device)[category]

    def sample_symmetric(self, category: torch.Tensor, symmetric: torch.Tensor) -> torch.Tensor:
        """(B,) bool: the sample's own flag (a mug with its handle hidden) or its category's."""
        return symmetric.bool() | self.category_symmetric(category)

    @abstractmethod
    def encode(self, rotation: torch.Tensor, category: torch.Tensor, symmetric: torch.Tensor
               ) -> tuple[torch.Tensor, torch.Tensor]:
        """Target and mask, both (B, D), from rotations (B, 3, 3), categories (B,) and per-sample symmetry (B,)."""

    @abstractmethod
    def decode(self, raw: torch.Tensor, category: torch.Tensor) -> torch.Tensor:
        """Proper rotations (B, 3, 3) from raw predictions (B, D) and categories (B,)."""

    def vectors(self, raw: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor] | None:
        """Predicted green and red vectors (B, 3) each, camera frame, for representations that have them."""
        return None


REPRESENTATIONS: dict[str, type[RotationRepresentation]] = {}


def register_representation(cls: type[RotationRepresentation]) -> type[RotationRepresentation]:
    """Class decorator: ``cls`` becomes buildable by ``cls.name``; the one step a new representation needs."""
    if cls.name in REPRESENTATIONS:
        raise ValueError(f"rotation representation {cls.name!r} is already registered")
    REPRESENTATIONS[cls.name] = cls
    return cls


def representation_class(config: RotationConfig) -> type[RotationRepresentation]:
    """The registered class ``config`` names, or ``ValueError`` if it has no such form."""
    cls = REPRESENTATIONS.get(config.name)
    if cls is None:
        raise ValueError(f"rotation.name: {config.name!r:.40} is not one of {tuple(REPRESENTATIONS)}")
    if config.decoupled and cls.decoupled_groups is None:
        raise ValueError(f"the {config.name} representation exists only in joint form (decoupled=False)")
    return cls


def representation_forms() -> list[tuple[str, bool]]:
    """Every registered (name, decoupled) pair, in registration order."""
    return [(name, decoupled) for name, cls in REPRESENTATIONS.items()
            for decoupled in ((True, False) if cls.decoupled_groups else (False,))]


def make_representation(config: RotationConfig, symmetric_category: torch.Tensor) -> RotationRepresentation:
    """The representation ``config`` describes, for categories symmetric about Y where ``symmetric_category``."""
    return representation_class(config)(config, symmetric_category)


def _full_mask(target: torch.Tensor) -> torch.Tensor:
    return torch.ones_like(target, dtype=torch.bool)


def _canonical_if(rotation: torch.Tensor, symmetric: torch.Tensor) -> torch.Tensor:
    return torch.where(symmetric[:, None, None], symmetric_canonical_rotation(rotation), rotation)


def _two_vector_rotation(green: torch.Tensor, red: torch.Tensor, green_obj: torch.Tensor, red_obj: torch.Tensor,
                         green_only: torch.Tensor) -> torch.Tensor:
    """Procrustes on unit directions (both vectors weigh the same, whatever their lengths), or green only."""
    cam = torch.stack([F.normalize(green, dim=-1, eps=_EPS), F.normalize(red, dim=-1, eps=_EPS)], 1)
    obj = torch.stack([green_obj, red_obj], 0).expand(green.shape[0], 2, 3).to(green)
    both = procrustes_rotation(obj, cam)
    return torch.where(green_only[:, None, None], rotation_from_y_axis(green), both)


@register_representation
class FlexibleVectorRotation(RotationRepresentation):
    """FVR: green and red vectors, each a (start, end) pair, raw = [g_start, g_end, r_start, r_end]."""

    name, label = "fvr", "FVR"
    joint_groups, decoupled_groups = (12,), (6, 6)

    def __init__(self, config: RotationConfig, symmetric_category: torch.Tensor) -> None:
        super().__init__(config, symmetric_category)
        q = fvr_frame(config.theta_r_deg, config.theta_g_deg)
        self.green_unit = q[:, 1]  # Q e_y
        self.red_unit = q[:, 0]  # Q e_x
        self.green_tilted = abs(math.remainder(config.theta_r_deg, 360.0)) > 1e-9

    def canonical_vectors(self, category: torch.Tensor, dtype: torch.dtype = torch.float64
                          ) -> tuple[torch.Tensor, torch.Tensor]:
        """Object-frame green and red vectors (B, 3) each; categories symmetric about Y keep green on +Y."""
        device = category.device
        g_tilt = self.green_unit.to(device, dtype)
        e_y = torch.tensor([0.0, 1.0, 0.0], dtype=dtype, device=device)
        sym = self.category_symmetric(category)[:, None]
        green = self.config.length_g * torch.where(sym, e_y, g_tilt)
        red = self.config.length_r * self.red_unit.to(device, dtype).expand_as(green)
        return green, red

    def encode(self, rotation, category, symmetric):
        symmetric = self.sample_symmetric(category, symmetric)
        green_obj, red_obj = self.canonical_vectors(category, rotation.dtype)
        green = (rotation @ green_obj[..., None])[..., 0]
        red = (rotation @ red_obj[..., None])[..., 0]
        zero = torch.zeros_like(green)
        target = torch.cat([zero, green, zero, red], -1)
        # Red is undefined for every object symmetric about Y; a tilted green too, for a sample whose
        # category keeps it tilted (a mug whose handle is hidden).
        red_ok = ~symmetric
        green_ok = ~(symmetric & ~self.category_symmetric(category)) if self.green_tilted else torch.ones_like(red_ok)
        mask = torch.cat([green_ok[:, None].expand(-1, 6), red_ok[:, None].expand(-1, 6)], -1)
        return target, mask

    def vectors(self, raw):
        return raw[:, 3:6] - raw[:, 0:3], raw[:, 9:12] - raw[:, 6:9]

    def decode(self, raw, category):
        green, red = self.vectors(raw)
        g_obj, r_obj = self.green_unit.to(raw), self.red_unit.to(raw)
        return _two_vector_rotation(green, red, g_obj, r_obj, self.category_symmetric(category))


@register_representation
class Rotation6D(RotationRepresentation):
    """R6D (Zhou et al.): raw = [R e_x, R e_y]; FVR with zero start points, theta = 0 and L = 1."""

    name, label = "r6d", "R6D"
    joint_groups, decoupled_groups = (6,), (3, 3)

    def encode(self, rotation, category, symmetric):
        symmetric = self.sample_symmetric(category, symmetric)
        target = matrix_to_rotation_6d(rotation)
        mask = torch.cat([(~symmetric)[:, None].expand(-1, 3), torch.ones_like(target[:, 3:], dtype=torch.bool)], -1)
        return target, mask

    def vectors(self, raw):
        return raw[:, 3:6], raw[:, 0:3]

    def decode(self, raw, category):
        green, red = self.vectors(raw)
        e = torch.eye(3, dtype=raw.dtype, device=raw.device)
        return _two_vector_rotation(green, red, e[1], e[0], self.category_symmetric(category))


@register_representation
class QuaternionRotation(RotationRepresentation):
    """Unit quaternion (x, y, z, w), target with w >= 0; decoupled: one decoder per component."""

    name, label = "quaternion", "Quaternion"
    joint_groups, decoupled_groups = (4,), (1, 1, 1, 1)

    def encode(self, rotation, category, symmetric):
        symmetric = self.sample_symmetric(category, symmetric)
        target = matrix_to_quaternion_xyzw(_canonical_if(rotation, symmetric))
        return target, _full_mask(target)

    def decode(self, raw, category):
        return quaternion_xyzw_to_matrix(raw)


@register_representation
class EulerRotation(RotationRepresentation):
    """Z-Y-X Euler angles (yaw, pitch, roll) in radians; decoupled: one decoder per angle."""

    name, label = "euler", "Euler"
    joint_groups, decoupled_groups = (3,), (1, 1, 1)

    def encode(self, rotation, category, symmetric):
        symmetric = self.sample_symmetric(category, symmetric)
        target = matrix_to_euler_zyx(_canonical_if(rotation, symmetric))
        return target, _full_mask(target)

    def decode(self, raw, category):
        return euler_zyx_to_matrix(raw)


@register_representation
class AxisAngleRotation(RotationRepresentation):
    """Joint: axis * angle (3). Decoupled, as in the paper: unit axis (3) and angle (1) apart."""

    name, label = "axis_angle", "Axis-angle"
    joint_groups, decoupled_groups = (3,), (3, 1)

    def encode(self, rotation, category, symmetric):
        symmetric = self.sample_symmetric(category, symmetric)
        aa = matrix_to_axis_angle(_canonical_if(rotation, symmetric))
        if not self.config.decoupled:
            return aa, _full_mask(aa)
        angle = aa.norm(dim=-1, keepdim=True)
        # The axis of the identity is arbitrary; +Z keeps the target finite.
        z = torch.tensor([0.0, 0.0, 1.0], dtype=aa.dtype, device=aa.device).expand_as(aa)
        axis = torch.where(angle > 1e-9, aa / angle.clamp_min(_EPS), z)
        target = torch.cat([axis, angle], -1)
        return target, _full_mask(target)

    def decode(self, raw, category):
        if not self.config.decoupled:
            return axis_angle_to_matrix(raw)
        return axis_angle_to_matrix(F.normalize(raw[:, :3], dim=-1, eps=_EPS) * raw[:, 3:4])


@register_representation
class MatrixRotation(RotationRepresentation):
    """The 9 entries of R (row-major); recovered as the nearest rotation (SVD)."""

    name, label = "matrix", "Matrix"
    joint_groups, decoupled_groups = (9,), None

    def encode(self, rotation, category, symmetric):
        symmetric = self.sample_symmetric(category, symmetric)
        target = _canonical_if(rotation, symmetric).reshape(-1, 9)
        return target, _full_mask(target)

    def decode(self, raw, category):
        return nearest_rotation(raw.view(-1, 3, 3))


@register_representation
class CornerRotation(RotationRepresentation):
    """The 8 corners of the cube [-h, h]^3 rotated by R (G2L-Net's 3D representation), raw = (8 x 3)."""

    name, label = "corners", "3D"
    joint_groups, decoupled_groups = (24,), None

    def canonical_corners(self, like: torch.Tensor) -> torch.Tensor:
        """(8, 3) in the corner order of docs/conventions.md (index 4 ix + 2 iy + iz)."""
        signs = torch.tensor([[ix, iy, iz] for ix in (-1, 1) for iy in (-1, 1) for iz in (-1, 1)],
                             dtype=like.dtype, device=like.device)
        return self.config.corner_half_extent * signs

    def encode(self, rotation, category, symmetric):
        symmetric = self.sample_symmetric(category, symmetric)
        corners = self.canonical_corners(rotation) @ _canonical_if(rotation, symmetric).transpose(-1, -2)
        target = corners.reshape(-1, 24)
        return target, _full_mask(target)

    def decode(self, raw, category):
        pred = raw.view(-1, 8, 3)
        pred = pred - pred.mean(dim=1, keepdim=True)  # the canonical corners are centred
        canon = self.canonical_corners(raw).expand_as(pred)
        return procrustes_rotation(canon, pred)


def fvr_frame(theta_r_deg: float, theta_g_deg: float) -> torch.Tensor:
    """``Q = Rx(theta_r) Ry(theta_g)`` (3, 3) float64: its Y and X columns are FVR's canonical directions.

    Tilting green (+Y) by theta_r about red (+X), then turning red by theta_g about the tilted green,
    is the same as ``Rx(theta_r) Ry(theta_g)``: Rot(Rx e_y, a) Rx = Rx Ry(a).
    """
    tr, tg = math.radians(theta_r_deg), math.radians(theta_g_deg)
    rx = torch.tensor([[1, 0, 0], [0, math.cos(tr), -math.sin(tr)], [0, math.sin(tr), math.cos(tr)]],
                      dtype=torch.float64)
    ry = torch.tensor([[math.cos(tg), 0, math.sin(tg)], [0, 1, 0], [-math.sin(tg), 0, math.cos(tg)]],
                      dtype=torch.float64)
    return rx @ ry

