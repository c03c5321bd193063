"""Where the shipped default models are (the pose model and the 2D detector): one definition for
``fsnet serve``, ``fsnet eval --checkpoint default`` and ``fsnet up``.

It is found from the installed code, not the working directory, so every folder finds it: the project
installs from its source tree (``pip install -e .``), which holds ``models/default/``. A wheel does not
carry the model: there ``FSNET_MODELS_DIR`` (or ``--checkpoint``) names a copy.
"""

from __future__ import annotations

from pathlib import Path

from pydantic import Field

from fsnet.shared.settings import FsnetSettings

DEFAULT_MODEL_DIR = Path(__file__).resolve().parents[1] / "models" / "default"
#: The shipped 2D detector (docs/detection.md), beside the pose model.
DEFAULT_DETECTOR_DIR = DEFAULT_MODEL_DIR.parent / "default-detector"


class DefaultModelSettings(FsnetSettings):
    """``FSNET_MODELS_DIR``: the settings of every command that takes the default model."""

    models_dir: Path = Field(default=DEFAULT_MODEL_DIR, description="the project's default model")
