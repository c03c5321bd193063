"""An exported model loaded for inference: its graph (PT2 or ONNX Runtime), then the post-processing in torch.

``load_export(folder)`` reads the sidecar (checked against the model file), runs the graph on explicit draws
and decodes its raw outputs with the same :func:`~fsnet.shared.model.fsnet.decode_outputs` as eager torch, so
``model(points, category)`` returns an :class:`~fsnet.shared.model.fsnet.FSNetOutput` and
``model.estimate(points, category, draws_per_object)`` the averaged poses, as :class:`FSNet` does. Shapes are
those of shared/export/graph.py.
"""

from __future__ import annotations

from pathlib import Path

import torch

from fsnet.shared.export.graph import graph_inputs, network_output
from fsnet.shared.export.sidecar import ExportSidecar
from fsnet.shared.model.averaging import AveragedPose, estimate_averaged
from fsnet.shared.model.draws import Draws, averaging_draws
from fsnet.shared.model.fsnet import FSNetOutput, NetworkOutput, config_representation, decode_outputs


class ExportedModel:
    """An export's graph (``path``, described by ``sidecar``); :func:`load_export` opens an export folder."""

    def __init__(self, sidecar: ExportSidecar, path: Path, threads: int | None = None) -> None:
        self.sidecar = sidecar
        self.config = sidecar.config
        self.representation = config_representation(self.config)
        self.mean_size_m = torch.tensor(self.config.mean_size_m, dtype=torch.float32)
        if sidecar.export_format == "onnx":
            from fsnet.shared.export.onnx import OrtNetwork

            self._run = OrtNetwork(path, threads)
        else:
            from fsnet.shared.export.pt2 import Pt2Network

            self._run = Pt2Network(path)

    def network(self, points: torch.Tensor, category: torch.Tensor, draws: Draws) -> NetworkOutput:
        """The graph's raw outputs for (B, N, 3) float32 points and (B,) int64 categories."""
        n = self.config.n_points
        if points.ndim != 3 or points.shape[1:] != (n, 3) or category.shape != points.shape[:1]:
            raise ValueError(f"an export of the {self.config.preset!r} model takes points (B, {n}, 3) and category "
                             f"(B,), got {tuple(points.shape)} and {tuple(category.shape)}")
        return network_output(self._run(graph_inputs(points.float(), category.long(), draws)))

    def __call__(self, points: torch.Tensor, category: torch.Tensor, draws: Draws | None = None) -> FSNetOutput:
        """Raw outputs and poses; ``draws=None``: every object gets the eval-mode draws (``eval_seed``)."""
        cfg = self.config
        if draws is None:
            draws = averaging_draws(len(points), 1, cfg.eval_seed, cfg.n_points, cfg.encoder.pool_rate, "cpu")
        net = self.network(points, category, draws)
        return decode_outputs(self.representation, self.mean_size_m, cfg.loss.length_unit_m, net, category.long())

    def estimate(self, points: torch.Tensor, category: torch.Tensor, draws_per_object: int = 1) -> AveragedPose:
        """B objects' poses, each averaged over ``draws_per_object`` seeded draws, as :meth:`FSNet.estimate`."""
        cfg = self.config
        return estimate_averaged(self, points, category, draws_per_object, cfg.eval_seed, cfg.encoder.pool_rate)


def load_export(directory: str | Path, threads: int | None = None) -> ExportedModel:
    """The export ``fsnet export`` wrote in ``directory``, its sidecar checked against its model file
    (ExportFileError otherwise); ``threads``: ONNX Runtime's intra-op threads (default: torch's)."""
    sidecar = ExportSidecar.read(Path(directory))
    return ExportedModel(sidecar, Path(directory) / sidecar.file, threads)
