"""Exported FS-Net models: PT2 (torch.export, the 3DGC kernels as custom ops) and ONNX, each with a JSON sidecar.

``export_checkpoint(checkpoint, "pt2" | "onnx", out)`` writes ``out/model.pt2`` or ``out/model.onnx`` and
``out/export.json`` (what ``fsnet export`` runs); ``load_export(out)`` runs one: ``model(points, category)``
and ``model.estimate(points, category, draws_per_object)`` as eager FS-Net. The graph is ``FSNet.network``
with its draws as inputs; the post-processing stays in torch. docs/model.md, "Export", has the formats, the
sidecar fields and the measured parity.
"""

from fsnet.shared.export.build import (
    TOLERANCE_DEG,
    TOLERANCE_MM,
    ExportError,
    ExportReport,
    Parity,
    export_checkpoint,
    export_model,
    parity,
)
from fsnet.shared.export.runtime import ExportedModel, load_export
from fsnet.shared.export.sidecar import (
    EXPORT_FORMATS,
    MODEL_FILES,
    SIDECAR,
    ExportFileError,
    ExportFormat,
    ExportSidecar,
)

__all__ = [
    "EXPORT_FORMATS",
    "MODEL_FILES",
    "SIDECAR",
    "TOLERANCE_DEG",
    "TOLERANCE_MM",
    "ExportError",
    "ExportFileError",
    "ExportFormat",
    "ExportReport",
    "ExportSidecar",
    "ExportedModel",
    "Parity",
    "export_checkpoint",
    "export_model",
    "load_export",
    "parity",
]
