"""Adam over the network's parameters, with the per-head learning-rate scales of ``OptimConfig``.

The public FS-Net code gives the rotation decoders 20 times and the translation network 10 times the
base rate. Each parameter group carries its ``lr_scale``; :func:`set_learning_rate` applies the
schedule's rate times that scale. With every scale 1 there is one group, as runs made before the
scales existed have, so they resume unchanged.
"""

from __future__ import annotations

import torch

from fsnet.shared.model.fsnet import FSNet
from fsnet.shared.train.config import OptimConfig


def build_optimizer(model: FSNet, optim: OptimConfig) -> torch.optim.Adam:
    """Adam with one group per learning-rate scale (one group when every scale is 1)."""
    scaled = {"rotation_head": optim.rotation_lr_scale, "residual_head": optim.residual_lr_scale}
    groups: dict[float, list[torch.nn.Parameter]] = {}
    for name, param in model.named_parameters():
        scale = scaled.get(name.split(".", 1)[0], 1.0)
        groups.setdefault(scale, []).append(param)
    return torch.optim.Adam([{"params": params, "lr": optim.lr * scale, "lr_scale": scale}
                             for scale, params in groups.items()],
                            lr=optim.lr, betas=optim.betas, weight_decay=optim.weight_decay)


def set_learning_rate(optimizer: torch.optim.Optimizer, lr: float) -> None:
    """Every group at ``lr`` times its ``lr_scale``."""
    for group in optimizer.param_groups:
        group["lr"] = lr * group.get("lr_scale", 1.0)
