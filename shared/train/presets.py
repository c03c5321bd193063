"""Training defaults that go with each model preset (shared/model/presets.py)."""

from __future__ import annotations

from dataclasses import replace

from fsnet.shared.train.config import OptimConfig, TrainConfig

TRAIN_PRESETS: dict[str, TrainConfig] = {
    # The paper's optimiser: Adam 1e-3, a quarter every 10 epochs (FS-Net: 1500 samples an epoch, batch 12).
    "paper": TrainConfig(batch_size=32, optim=OptimConfig(lr=1e-3, lr_decay=0.25, lr_decay_every=20_000)),
    # The same schedule compressed to a CPU budget of a few thousand steps.
    "cpu": TrainConfig(batch_size=32, optim=OptimConfig(lr=1e-3, lr_decay=0.25, lr_decay_every=2_000)),
}


def preset_train_defaults(name: str) -> TrainConfig:
    if name not in TRAIN_PRESETS:
        raise ValueError(f"unknown preset {name!r}; one of {sorted(TRAIN_PRESETS)}")
    return TRAIN_PRESETS[name]


def finetune_optim(optim: OptimConfig) -> OptimConfig:
    """The schedule of a run that starts from a trained model (``--init-from``) and sets no ``--lr``: the
    preset's third stage (``lr * lr_decay ** 2``), so fine-tuning refines the model instead of undoing it
    at the rate of a run from scratch."""
    return replace(optim, lr=optim.lr * optim.lr_decay ** 2)
