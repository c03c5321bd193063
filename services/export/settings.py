"""Settings of ``fsnet export`` (``FSNET_*`` variables, matching flags)."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, field_validator

from fsnet.shared.default_model import DefaultModelSettings

# fsnet.shared.export.EXPORT_FORMATS, spelled out: `fsnet --help` must not import torch (a test holds them equal).
ExportFormatName = Literal["pt2", "onnx"]


class ExportSettings(DefaultModelSettings):
    """``fsnet export``: a pose model into PT2 or ONNX with a JSON sidecar (docs/model.md, "Export")."""

    checkpoint: str = Field(default="default", min_length=1, description=(
        "'default' (the shipped model), a checkpoint folder, its model.safetensors or a run folder (its newest "
        "checkpoint)"))
    format: ExportFormatName = Field(default="pt2", description=(
        "pt2: torch.export, the 3DGC kernels kept as this package's custom ops (runs with torch and fsnet "
        "installed); onnx: standard operators for ONNX Runtime (needs the export extra)"))
    out: Path = Field(description="folder for model.pt2 or model.onnx and export.json: new, empty, or an earlier "
                                  "export (replaced)")

    @field_validator("checkpoint")
    @classmethod
    def _checkpoint_exists(cls, value: str) -> str:
        if value != "default" and not Path(value).exists():
            raise ValueError(f"checkpoint {value!r} does not exist ('default', or a checkpoint or run folder)")
        return value

    @property
    def checkpoint_path(self) -> Path:
        return self.models_dir if self.checkpoint == "default" else Path(self.checkpoint)
