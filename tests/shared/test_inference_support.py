"""Test support for the inference tests: a real tiny torch model with FS-Net's interface, and
checkpoints of it in the trainer's layout.

The network (shared/model) is built by another issue; this stand-in follows its interface
(``model(points, category)`` -> rotation, translation_m, size_m) so the whole service is exercised
for real (torch forward passes, safetensors files, the training crop, zenoh, HTTP). Tests only.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch

from fsnet.shared.categories import CATEGORIES, MEAN_SIZE_M
from fsnet.shared.geometry.rotations import is_rotation_matrix
from fsnet.shared.inference import ModelIdentity, ModelInfo, TorchPoseModel
from fsnet.shared.train.checkpoint import save_checkpoint

N_POINTS = 64


class TinyOutput(NamedTuple):
    rotation: torch.Tensor
    translation_m: torch.Tensor
    size_m: torch.Tensor


class TinyPoseNet(torch.nn.Module):
    """A PointNet-sized network called like FSNet: ``model(points (B,N,3), category (B,))``."""

    def __init__(self, hidden: int = 32):
        super().__init__()
        self.points = torch.nn.Sequential(torch.nn.Linear(3, hidden), torch.nn.ReLU(), torch.nn.Linear(hidden, hidden))
        self.head = torch.nn.Linear(hidden + len(CATEGORIES), 12)
        self.register_buffer("mean_size", torch.tensor([MEAN_SIZE_M[c] for c in CATEGORIES], dtype=torch.float32))

    def forward(self, points: torch.Tensor, category: torch.Tensor) -> TinyOutput:
        centre = points.mean(dim=1)
        feature = self.points(points - centre[:, None]).amax(dim=1)
        onehot = torch.nn.functional.one_hot(category, len(CATEGORIES)).float()
        x = self.head(torch.cat([feature, onehot], dim=-1))
        a = x[:, 0:3] + torch.tensor([1.0, 0.0, 0.0])
        b = x[:, 3:6] + torch.tensor([0.0, 1.0, 0.0])
        c1 = torch.nn.functional.normalize(a, dim=-1)
        c2 = torch.nn.functional.normalize(b - (c1 * b).sum(-1, keepdim=True) * c1, dim=-1)
        rotation = torch.stack([c1, c2, torch.cross(c1, c2, dim=-1)], dim=-1)
        translation = centre + 0.01 * torch.tanh(x[:, 6:9])
        size = self.mean_size[category] * torch.exp(0.1 * torch.tanh(x[:, 9:12]))
        return TinyOutput(rotation, translation, size)


def tiny_model_json(hidden: int = 32, n_points: int = N_POINTS) -> dict[str, Any]:
    return {"tiny": {"hidden": hidden}, "n_points": n_points, "preset": "tiny-test", "representation": "r6d",
            "categories": list(CATEGORIES)}


def tiny_factory(model_json: dict[str, Any], weights: dict[str, torch.Tensor], identity: ModelIdentity
                 ) -> TorchPoseModel:
    """The :data:`ModelFactory` of :class:`TinyPoseNet` (what ``fsnet_factory`` is for FSNet)."""
    module = TinyPoseNet(**model_json["tiny"])
    module.load_state_dict(weights)
    info = ModelInfo(identity.version, identity.sha256, identity.origin, int(model_json["n_points"]),
                     model_json["preset"], model_json["representation"], tuple(model_json["categories"]),
                     identity.crop, identity.config_sha256)
    return TorchPoseModel(module, info)


def wait_for(condition: Callable[[], object], timeout_s: float = 20.0, what: str = "condition") -> None:
    """Poll ``condition`` until it is true; fail the test naming ``what`` after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.01)


def write_checkpoint(run_dir: Path, step: int, seed: int, hidden: int = 32, n_points: int = N_POINTS) -> Path:
    """A checkpoint of a freshly initialised TinyPoseNet, written by the trainer's own checkpoint code."""
    torch.manual_seed(seed)
    module = TinyPoseNet(hidden)
    return save_checkpoint(run_dir, step, module.state_dict(), tiny_model_json(hidden, n_points), None, {}).path


def test_tiny_model_follows_the_fsnet_interface(tmp_path):
    from fsnet.shared.inference import load_checkpoint_model

    model = load_checkpoint_model(write_checkpoint(tmp_path, 5, seed=1), tiny_factory)
    assert model.info.version == f"{tmp_path.name}-step000005" and model.info.n_points == N_POINTS
    points = (np.random.default_rng(0).normal(0, 0.03, (4, N_POINTS, 3)) + [0.1, 0.0, 0.8]).astype(np.float32)
    out = model.predict(points, np.array([0, 1, 4, 5]))
    assert out.rotation.shape == (4, 3, 3) and all(is_rotation_matrix(R) for R in out.rotation)
    np.testing.assert_allclose(out.translation_m, points.mean(axis=1), atol=0.011)
    assert np.all(out.size_m > 0)
