"""PT2: the captured network saved by ``torch.export.save``, its 3DGC kernels kept as this project's custom ops.

Running one needs torch and this package (importing ``fsnet.shared.model`` registers the ops); the ops run the
native kernels where they build and the torch kernels elsewhere, so a file exported here runs on a machine
without a compiler too. ``torch.export.load`` unpickles: a PT2 file is trusted like code, never loaded from
the network (the serving path takes checkpoints, whose weights are safetensors).
"""

from __future__ import annotations

from pathlib import Path

import torch

import fsnet.shared.model.fsnet  # noqa: F401  (registers the fsnet:: custom ops the program calls)


def save_pt2(program: torch.export.ExportedProgram, path: Path) -> None:
    torch.export.save(program, str(path))


class Pt2Network:
    """A PT2 file's program: the five graph inputs in, its outputs out."""

    def __init__(self, path: Path) -> None:
        self._module = torch.export.load(str(path)).module()

    def __call__(self, inputs: tuple[torch.Tensor, ...]) -> list[torch.Tensor]:
        with torch.no_grad():
            return list(self._module(*inputs))
