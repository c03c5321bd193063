"""Typed configuration of the paper's studies: budgets, data splits, one run's specification.

A :class:`RunSpec` is one training run plus its evaluation: the model config, the train config, the
share of the training set and the splits it is scored on. Its :meth:`RunSpec.identity` is saved as
``spec.json`` in the run folder; a later invocation that plans the same name with another identity
is refused rather than mixing results. :class:`ExperimentSettings` (saved as ``experiment.json``)
names the data folders and the evaluation protocol every run of an experiment shares.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from fsnet.shared.augment.cage import DeformConfig
from fsnet.shared.config import jsonable
from fsnet.shared.model.config import FSNetConfig
from fsnet.shared.model.presets import preset_config
from fsnet.shared.train.config import TrainConfig
from fsnet.shared.train.presets import preset_train_defaults

BudgetName = Literal["smoke", "small", "paper"]
BUDGET_NAMES: tuple[str, ...] = ("smoke", "small", "paper")
Split = Literal["val", "test"]
BoxSource = Literal["gt", "jitter"]

#: The paper's FVR search grids (section 5, "Rotation Representation Comparison").
FVR_LENGTHS: tuple[float, ...] = (1.0, 10.0, 50.0, 100.0, 200.0, 500.0, 1000.0)
FVR_ANGLES_DEG: tuple[float, ...] = tuple(float(a) for a in range(0, 360, 30))


@dataclass(frozen=True)
class Budget:
    """How much training each run of an experiment gets, and the grids that scale with the budget.

    Attributes:
        name: ``smoke`` (seconds, checks the wiring), ``small`` (the ``cpu`` preset, hours on a 2-core
            CPU) or ``paper`` (the ``paper`` preset, for GPUs).
        preset: the model preset (shared/model/presets.py) and its training defaults.
        steps: training steps of every run.
        batch_size: objects per step.
        lr_decay_every: steps between learning-rate drops (x lr_decay of the preset).
        warmup_steps: linear learning-rate warm-up.
        checkpoint_every: steps between checkpoints (an interrupted run resumes from the last one).
        seeds: seeds of the rows the experiment repeats (rotations: FVR and R6D; ablation: every row).
        eval_max_frames: score only the first N frames of each evaluation split (None: all).
        lengths: the FVR length grid (fvr-search).
        angles_deg: the FVR angle grid for theta_g and theta_r (fvr-search).
        fractions: shares of the training scenes (data-size).
        rows: keep only these rows (by key) of the experiment's table (rotations, ablation); None: all.
    """

    name: str
    preset: str
    steps: int
    batch_size: int
    lr_decay_every: int
    warmup_steps: int
    checkpoint_every: int
    seeds: tuple[int, ...] = (0,)
    eval_max_frames: int | None = None
    lengths: tuple[float, ...] = FVR_LENGTHS
    angles_deg: tuple[float, ...] = FVR_ANGLES_DEG
    fractions: tuple[float, ...] = (0.05, 0.1, 0.2, 0.5, 1.0)
    rows: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        for name in ("steps", "batch_size", "lr_decay_every", "checkpoint_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"Budget.{name} must be >= 1, got {getattr(self, name)}")
        if not self.seeds:
            raise ValueError("Budget.seeds must name at least one seed")
        if not all(0 < f <= 1 for f in self.fractions):
            raise ValueError(f"Budget.fractions must lie in (0, 1], got {self.fractions}")

    def model_config(self, **overrides: Any) -> FSNetConfig:
        return preset_config(self.preset, **overrides)

    def train_config(self, model: FSNetConfig, seed: int, deform: bool = True) -> TrainConfig:
        """The preset's training defaults with this budget's steps, schedule and ``seed``; DEF off when asked."""
        defaults = preset_train_defaults(self.preset)
        optim = dataclasses.replace(defaults.optim, lr_decay_every=self.lr_decay_every,
                                    warmup_steps=self.warmup_steps)
        sample = dataclasses.replace(defaults.sample,
                                     crop=dataclasses.replace(defaults.sample.crop, n_points=model.n_points))
        augment = defaults.augment
        if not deform:
            augment = dataclasses.replace(augment, deform=DeformConfig(probability=0.0))
        return dataclasses.replace(defaults, steps=self.steps, batch_size=self.batch_size, seed=seed,
                                   checkpoint_every=min(self.checkpoint_every, self.steps), keep_last=1,
                                   log_every=min(10, self.steps), optim=optim, sample=sample, augment=augment)


@dataclass(frozen=True)
class DataPaths:
    """BOP dataset folders: training frames, the validation split (selection; None where unused), the test split."""

    train: Path = Path("data/train")
    val: Path | None = Path("data/val")
    test: Path = Path("data/test")

    def split(self, name: str) -> Path:
        if name not in ("val", "test"):
            raise ValueError(f"unknown evaluation split {name!r}: val or test")
        path = getattr(self, name)
        if path is None:
            raise ValueError(f"this experiment needs a {name} split")
        return Path(path)


@dataclass(frozen=True)
class ExperimentSettings:
    """What every run of one experiment shares; saved as ``experiment.json`` in ``out``."""

    experiment: str
    budget: Budget
    data: DataPaths = field(default_factory=DataPaths)
    out: Path = Path("runs/experiments")
    boxes: BoxSource = "gt"  # 2D boxes of the evaluation: ground truth (the paper's ablation) or jittered
    eval_seed: int = 0
    torch_threads: int | None = 1  # CPU runs: intra-op threads (1 is fastest on a loaded 2-core CPU)
    devices: tuple[str, ...] | None = None  # None: every CUDA device, else the CPU

    def identity(self) -> dict[str, Any]:
        """What a resumed invocation must agree on (the budget itself is checked run by run)."""
        return {"experiment": self.experiment, "budget": self.budget.name,
                "data": {k: None if v is None else str(Path(v).resolve())
                         for k, v in dataclasses.asdict(self.data).items()},
                "boxes": self.boxes, "eval_seed": self.eval_seed}

    def to_json(self) -> str:
        body = {**self.identity(), "budget_config": jsonable(self.budget), "out": str(self.out),
                "torch_threads": self.torch_threads, "devices": list(self.devices) if self.devices else None}
        return json.dumps(body, indent=2, sort_keys=True) + "\n"


@dataclass(frozen=True)
class RunSpec:
    """One training run and the splits it is evaluated on.

    ``tags`` describe the run for the report (representation, seed, switches, ...); they are saved but
    are not part of the identity.
    """

    name: str
    model: FSNetConfig
    train: TrainConfig
    eval_splits: tuple[str, ...] = ("test",)
    train_fraction: float = 1.0
    subset_seed: int = 0
    tags: dict[str, Any] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        if not self.name or "/" in self.name or self.name.startswith("."):
            raise ValueError(f"bad run name {self.name!r}")
        if not 0 < self.train_fraction <= 1:
            raise ValueError(f"train_fraction must lie in (0, 1], got {self.train_fraction}")
        for split in self.eval_splits:
            if split not in ("val", "test"):
                raise ValueError(f"unknown evaluation split {split!r}")

    def identity(self) -> dict[str, Any]:
        return {"name": self.name, "model": self.model.to_dict(), "train": self.train.to_dict(),
                "eval_splits": list(self.eval_splits), "train_fraction": self.train_fraction,
                "subset_seed": self.subset_seed}

    def to_json(self) -> str:
        return json.dumps({**self.identity(), "tags": jsonable(self.tags)}, indent=2, sort_keys=True) + "\n"
