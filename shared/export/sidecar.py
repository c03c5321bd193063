"""The JSON sidecar of an exported model: ``export.json`` beside ``model.pt2`` or ``model.onnx``.

It says everything needed to feed the graph and to read its answer without this project's checkpoint: the
preset, the categories (the one-hot order of ``category``), the rotation representation, the crop that makes
the ``points`` input (shared/data/crop.py), the eval seed of the draws, every input's and output's name, shape
and dtype, and what the post-processing does, with the model's whole ``model.json`` (``model``) to rebuild it.
``parity`` records how close the export came to eager torch when it was written. The sidecar is written last:
a folder without one (or whose model file's SHA-256 is not the one it names) is not an export.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, get_args

import torch

import fsnet.shared
from fsnet.shared.config import from_dict
from fsnet.shared.data import CropConfig
from fsnet.shared.model.checkpoint import ModelCheckpointError, config_from_json
from fsnet.shared.model.config import FSNetConfig

ExportFormat = Literal["pt2", "onnx"]
EXPORT_FORMATS: tuple[str, ...] = get_args(ExportFormat)
SIDECAR = "export.json"
MODEL_FILES: dict[str, str] = {"pt2": "model.pt2", "onnx": "model.onnx"}
FORMAT = "fsnet-export"
#: 2: the graph no longer outputs the reconstruction (shared/export/graph.py); a v1 export is refused, re-export it.
FORMAT_VERSION = 2
POST_PROCESSING = ("fsnet.shared.model.fsnet.decode_outputs: rotation = the representation's decode of rotation_raw "
                   "(an SVD Procrustes fit for fvr and r6d); translation_m = centre_m + translation_residual * "
                   "length_unit_m; size_m = max(mean_size_m[category] + size_residual * length_unit_m, 0.001)")


class ExportFileError(ValueError):
    """A folder that is not a complete export of this format version, or whose files disagree with its sidecar."""


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


@dataclass(frozen=True)
class ExportSidecar:
    """One export's description (see the module docstring); :meth:`to_json` is the file's content."""

    export_format: ExportFormat
    model_json: dict[str, Any]  # the checkpoint's model.json
    config: FSNetConfig
    crop: CropConfig
    file_sha256: str
    inputs: list[dict[str, Any]]
    outputs: list[dict[str, Any]]
    source: dict[str, Any]  # checkpoint, version, weights_sha256
    parity: dict[str, Any]
    onnx_opset: int | None = None

    @property
    def file(self) -> str:
        return MODEL_FILES[self.export_format]

    def to_json(self) -> dict[str, Any]:
        cfg = self.config
        return {
            "format": FORMAT, "format_version": FORMAT_VERSION, "export_format": self.export_format,
            "file": self.file, "file_sha256": self.file_sha256,
            **({"onnx_opset": self.onnx_opset} if self.onnx_opset is not None else {}),
            "preset": cfg.preset, "categories": list(cfg.categories), "representation": cfg.to_dict()["rotation"],
            "crop": dataclasses.asdict(self.crop), "n_points": cfg.n_points, "eval_seed": cfg.eval_seed,
            "inputs": self.inputs, "outputs": self.outputs,
            "post_processing": POST_PROCESSING, "length_unit_m": cfg.loss.length_unit_m,
            "parity": self.parity, "source": self.source,
            "code_version": fsnet.shared.__version__, "torch_version": torch.__version__,
            "model": self.model_json,
        }

    def write(self, directory: Path) -> None:
        from fsnet.shared.files import write_atomic

        write_atomic(directory / SIDECAR, json.dumps(self.to_json(), indent=2) + "\n")

    @classmethod
    def read(cls, directory: Path) -> ExportSidecar:
        """The sidecar of export folder ``directory``, checked against its model file.

        Raises:
            ExportFileError: no sidecar, another format or version, a malformed model or crop, a missing model
                file or one whose SHA-256 differs.
        """
        path = Path(directory) / SIDECAR
        if not path.is_file():
            raise ExportFileError(f"{directory} is not an exported model (no {SIDECAR}; fsnet export writes one)")
        try:
            data = json.loads(path.read_text())
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            raise ExportFileError(f"{path}: not JSON ({e})") from None
        if not isinstance(data, dict) or data.get("format") != FORMAT or data.get("format_version") != FORMAT_VERSION:
            raise ExportFileError(f"{path} is not an {FORMAT} v{FORMAT_VERSION} sidecar")
        export_format = data.get("export_format")
        if export_format not in EXPORT_FORMATS:
            raise ExportFileError(f"{path}: export_format {export_format!r} is not one of {EXPORT_FORMATS}")
        try:
            config = config_from_json(data.get("model") or {}, source=f"{path}: model")
            crop = from_dict(CropConfig, data.get("crop"), f"{path}: crop")
        except (ModelCheckpointError, ValueError) as e:
            raise ExportFileError(str(e)) from None
        sidecar = cls(export_format=export_format, model_json=data["model"], config=config, crop=crop,
                      file_sha256=str(data.get("file_sha256")), inputs=data.get("inputs", []),
                      outputs=data.get("outputs", []), source=data.get("source", {}), parity=data.get("parity", {}),
                      onnx_opset=data.get("onnx_opset"))
        model_file = Path(directory) / sidecar.file
        if not model_file.is_file():
            raise ExportFileError(f"{directory}: {sidecar.file} is missing")
        if file_sha256(model_file) != sidecar.file_sha256:
            raise ExportFileError(f"{model_file}: its SHA-256 is not the one {SIDECAR} names (a partial or replaced "
                                  f"file; export again)")
        return sidecar
