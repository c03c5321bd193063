"""Online augmentation of a collated batch on the training device: deform, perturb, jitter.

Order and effect on the batch keys (shared/data/collate.py):

1. box-cage deformation (shared/augment/cage.py): object points, ``translation_m``, ``size_m``;
2. rigid perturbation (shared/augment/rigid.py): all points, ``rotation``, ``translation_m``;
3. point jitter (shared/augment/point_jitter.py): all points.

Every other key passes through unchanged; ``seg`` stays valid because no point changes its label.
All randomness comes from one ``torch.Generator`` on the batch's device, in a fixed order and shape,
so a seed fixes the result on a given device (CPU and CUDA streams differ).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from fsnet.shared.augment.cage import DeformConfig, apply_cage_deformation, sample_cage_deformations
from fsnet.shared.augment.cage_rules import CageRuleTables, rule_tables
from fsnet.shared.augment.point_jitter import PointJitterConfig, jitter_points
from fsnet.shared.augment.rigid import RigidPerturbConfig, apply_rigid_perturbation, sample_rigid_perturbations
from fsnet.shared.config import Config

REQUIRED_KEYS = ("points", "seg", "category", "rotation", "translation_m", "size_m")


@dataclass(frozen=True)
class AugmentConfig(Config):
    """The three online augmentations; each has its own probability or scale (0 turns it off)."""

    deform: DeformConfig = field(default_factory=DeformConfig)
    rigid: RigidPerturbConfig = field(default_factory=RigidPerturbConfig)
    jitter: PointJitterConfig = field(default_factory=PointJitterConfig)


class BatchAugmenter:
    """Augments collated batches; keeps the per-category rule tables cached per device and dtype."""

    def __init__(self, config: AugmentConfig | None = None) -> None:
        self.config = config if config is not None else AugmentConfig()
        self._tables: dict[tuple[torch.device, torch.dtype], CageRuleTables] = {}

    def __call__(self, batch: dict[str, torch.Tensor], generator: torch.Generator) -> dict[str, torch.Tensor]:
        """A new batch dict with augmented ``points``, ``rotation``, ``translation_m`` and ``size_m``.

        Args:
            batch: collated batch (at least :data:`REQUIRED_KEYS`), all on one device.
            generator: torch generator on that device.
        """
        missing = [k for k in REQUIRED_KEYS if k not in batch]
        if missing:
            raise ValueError(f"batch lacks keys {missing}")
        points = batch["points"]
        if not points.is_floating_point() or points.ndim != 3 or points.shape[-1] != 3:
            raise ValueError(f"batch['points'] must be a (B, N, 3) float tensor, got {points.dtype} "
                             f"{tuple(points.shape)}")
        if generator.device.type != points.device.type:
            raise ValueError(f"generator is on {generator.device} but the batch is on {points.device}")
        dtype = points.dtype
        rotation, translation, size = (batch[k].to(dtype) for k in ("rotation", "translation_m", "size_m"))

        deformation = sample_cage_deformations(batch["category"], self.config.deform, generator, dtype,
                                               tables=self._rule_tables(points.device, dtype))
        points, translation, size = apply_cage_deformation(points, batch["seg"], rotation, translation, size,
                                                           deformation)
        rigid = self.config.rigid
        delta_R, delta_t = sample_rigid_perturbations(points.shape[0], rigid, generator, dtype)
        points, rotation, translation = apply_rigid_perturbation(points, rotation, translation, delta_R,
                                                                 delta_t, rigid.pivot)
        points = jitter_points(points, self.config.jitter, generator)
        return {**batch, "points": points, "rotation": rotation, "translation_m": translation, "size_m": size}

    def _rule_tables(self, device: torch.device, dtype: torch.dtype) -> CageRuleTables:
        key = (device, dtype)
        if key not in self._tables:
            self._tables[key] = rule_tables(self.config.deform.rules, device, dtype)
        return self._tables[key]
