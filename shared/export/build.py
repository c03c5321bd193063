"""``fsnet export``: a checkpoint into a PT2 or ONNX model and its sidecar, checked against eager torch first.

The checkpoint is read like any served one (shared/inference/checkpoints.py: size limits, the config checked
against the weights, the recorded crop typed); the eval-mode network is captured once (shared/export/graph.py)
and written in the asked format. Before the sidecar is written, the written file is loaded back and run
beside eager torch on synthetic crops: poses further apart than :data:`TOLERANCE_DEG` or :data:`TOLERANCE_MM`
refuse the export. The folder is new, empty, or an earlier export (replaced); its sidecar is removed first
and written last, so an interrupted export leaves no folder that reads as complete.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from fsnet.shared.data import CropConfig
from fsnet.shared.export.graph import INPUT_NAMES, OUTPUT_NAMES, capture, example_inputs, tensor_specs
from fsnet.shared.export.sidecar import MODEL_FILES, SIDECAR, ExportFormat, ExportSidecar, file_sha256
from fsnet.shared.geometry.rotations import geodesic_angle_deg
from fsnet.shared.model.fsnet import FSNet, FSNetOutput

#: How close an export's poses must be to eager torch's (the issue's target, on the test split's objects).
TOLERANCE_DEG = 0.1
TOLERANCE_MM = 1.0
#: Synthetic crops of the check at export time (the parity tests run real rendered objects).
CHECK_BATCH = 8


class ExportError(ValueError):
    """An export that cannot be made: no checkpoint there, an unusable output folder, poses off eager torch."""


@dataclass(frozen=True)
class Parity:
    """The largest differences between two sets of outputs of the same objects."""

    objects: int
    seg_logits_max_abs: float
    rotation_deg_max: float
    translation_mm_max: float
    size_mm_max: float
    object_index_equal: bool

    @property
    def within_tolerance(self) -> bool:
        return (self.rotation_deg_max <= TOLERANCE_DEG and self.translation_mm_max <= TOLERANCE_MM
                and self.size_mm_max <= TOLERANCE_MM)

    def describe(self) -> str:
        return (f"{self.rotation_deg_max:.2g} deg, {self.translation_mm_max:.2g} mm (translation), "
                f"{self.size_mm_max:.2g} mm (size), segmentation logits {self.seg_logits_max_abs:.2g} on "
                f"{self.objects} objects")


def parity(expected: FSNetOutput, got: FSNetOutput) -> Parity:
    """How far ``got`` is from ``expected`` (B objects each)."""
    def mm(a: torch.Tensor, b: torch.Tensor) -> float:
        return 1e3 * float((a.double() - b.double()).norm(dim=-1).max())

    angle = geodesic_angle_deg(expected.rotation.double().numpy(), got.rotation.double().numpy())
    return Parity(objects=len(expected.rotation),
                  seg_logits_max_abs=float((expected.seg_logits - got.seg_logits).abs().max()),
                  rotation_deg_max=float(np.max(angle)),
                  translation_mm_max=mm(expected.translation_m, got.translation_m),
                  size_mm_max=mm(expected.size_m, got.size_m),
                  object_index_equal=bool(torch.equal(expected.object_index, got.object_index)))


@dataclass(frozen=True)
class ExportReport:
    directory: Path
    sidecar: ExportSidecar
    parity: Parity


def _prepare(out: Path) -> None:
    """Make ``out`` ready for an export: new, empty, or an earlier export whose files go (sidecar first)."""
    if out.exists() and not out.is_dir():
        raise ExportError(f"--out {str(out)!r} is a file, not a folder")
    if out.is_dir():
        ours = {SIDECAR, *MODEL_FILES.values()}
        others = sorted(p.name for p in out.iterdir() if p.name not in ours)
        if others:
            raise ExportError(f"--out {str(out)!r} holds other files ({', '.join(others[:3])}): give a new or empty "
                              "folder, or an earlier export")
        for name in (SIDECAR, *MODEL_FILES.values()):
            (out / name).unlink(missing_ok=True)
    out.mkdir(parents=True, exist_ok=True)


def export_model(model: FSNet, export_format: ExportFormat, out: Path, model_json: dict, crop: CropConfig,
                 source: dict) -> ExportReport:
    """Write ``model`` (any mode; exported in eval mode) to ``out`` as ``export_format``, with its sidecar.

    Args:
        model_json: the checkpoint's ``model.json`` (the sidecar's ``model``).
        crop: the crop the model was trained with.
        source: where it came from (checkpoint, version, weights_sha256), recorded as is.
    Raises:
        ExportError: see the module docstring; MissingExtraError (shared/export/onnx.py) for ONNX without the
            export extra.
    """
    if export_format == "onnx":
        from fsnet.shared.export.onnx import require

        require()  # the exporter and the runtime of the check, before anything is written
    model = model.eval()
    out = Path(out)
    _prepare(out)
    program = capture(model)
    inputs = example_inputs(model)
    path = out / MODEL_FILES[export_format]
    tmp = out / f".tmp-{path.name}"  # torch.export.save wants the .pt2 suffix
    opset = None
    try:
        if export_format == "onnx":
            from fsnet.shared.export.onnx import save_onnx

            opset = save_onnx(program, inputs, tmp)
        else:
            from fsnet.shared.export.pt2 import save_pt2

            save_pt2(program, tmp)
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    with torch.no_grad():
        outputs = program.module()(*inputs)
    sidecar = ExportSidecar(export_format=export_format, model_json=model_json, config=model.config, crop=crop,
                            file_sha256=file_sha256(path), inputs=tensor_specs(INPUT_NAMES, inputs),
                            outputs=tensor_specs(OUTPUT_NAMES, outputs), source=source, parity={},
                            onnx_opset=opset)
    check = _check(model, sidecar, out)
    if not check.within_tolerance:
        path.unlink()
        raise ExportError(f"the exported model's poses differ from eager torch by {check.describe()}: over the "
                          f"{TOLERANCE_DEG} deg / {TOLERANCE_MM} mm tolerance; nothing was written")
    sidecar = ExportSidecar(**{**sidecar.__dict__, "parity": {
        "checked_on": f"{check.objects} synthetic crops at export", **check.__dict__}})
    sidecar.write(out)
    return ExportReport(out, sidecar, check)


def _check(model: FSNet, sidecar: ExportSidecar, out: Path) -> Parity:
    """The written file, loaded back, against eager torch on :data:`CHECK_BATCH` synthetic crops."""
    from fsnet.shared.export.runtime import ExportedModel

    exported = ExportedModel(sidecar, out / sidecar.file)
    points, category, *_ = example_inputs(model, CHECK_BATCH)
    with torch.no_grad():
        return parity(model(points, category), exported(points, category))


def export_checkpoint(checkpoint: Path, export_format: ExportFormat, out: Path) -> ExportReport:
    """The checkpoint at ``checkpoint`` (a checkpoint folder, its weights file or a run folder) exported to ``out``."""
    from fsnet.shared.inference.checkpoints import (
        ModelLoadError,
        load_checkpoint_model,
        parse_model_json,
        resolve_checkpoint,
    )
    from fsnet.shared.inference.model import fsnet_factory
    from fsnet.shared.train.checkpoint import MODEL_JSON

    path = resolve_checkpoint(Path(checkpoint))
    if path is None:
        raise ExportError(f"--checkpoint {str(checkpoint)!r} is not a checkpoint, its model.safetensors or a run "
                          "folder with checkpoints")
    try:
        served = load_checkpoint_model(path, fsnet_factory)
        model_json = parse_model_json((path / MODEL_JSON).read_bytes(), str(path))
    except ModelLoadError as e:
        raise ExportError(str(e)) from None
    source = {"checkpoint": str(path), "version": served.info.version, "weights_sha256": served.info.sha256}
    return export_model(served.module, export_format, out, model_json, served.info.crop, source)
