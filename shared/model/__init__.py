"""FS-Net with the flexible vector-based rotation representation (FVR): network, losses, checkpoints.

``FSNet(config)`` (or ``config.setup()``) builds the network; ``model(points, category)`` returns an
:class:`FSNetOutput`; ``model.loss(out, batch)`` the loss terms. docs/model.md describes the design.
"""

from fsnet.shared.model.checkpoint import (
    ModelCheckpointError,
    PresetMismatchError,
    build_model,
    load_model,
    model_json,
    model_state,
    save_model,
)
from fsnet.shared.model.config import (
    EncoderConfig,
    FSNetConfig,
    HeadsConfig,
    LossConfig,
    RotationConfig,
)
from fsnet.shared.model.fsnet import FSNet, FSNetOutput
from fsnet.shared.model.losses import BATCH_KEYS, fsnet_loss
from fsnet.shared.model.presets import PRESETS, cpu_config, paper_config, preset_config
from fsnet.shared.model.representations import (
    REPRESENTATIONS,
    RotationRepresentation,
    make_representation,
    register_representation,
    representation_forms,
)

__all__ = [
    "BATCH_KEYS",
    "PRESETS",
    "REPRESENTATIONS",
    "EncoderConfig",
    "FSNet",
    "FSNetConfig",
    "FSNetOutput",
    "HeadsConfig",
    "LossConfig",
    "ModelCheckpointError",
    "PresetMismatchError",
    "RotationConfig",
    "RotationRepresentation",
    "build_model",
    "cpu_config",
    "fsnet_loss",
    "load_model",
    "make_representation",
    "model_json",
    "model_state",
    "paper_config",
    "preset_config",
    "register_representation",
    "representation_forms",
    "save_model",
]
