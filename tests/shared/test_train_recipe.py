"""The training recipe's switches: per-head learning rates, the pose heads on the predicted mask."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from fsnet.shared.model.presets import preset_config
from fsnet.shared.train.config import OptimConfig
from fsnet.shared.train.loop import Trainer
from fsnet.shared.train.optimizer import build_optimizer, set_learning_rate
from tests.shared.test_trainer import CPU, frames, small_run  # noqa: F401  (frames is a fixture)

HEAD_RATES = OptimConfig(rotation_lr_scale=20.0, residual_lr_scale=10.0)


def test_each_head_gets_its_scale_and_every_parameter_one_group():
    model = preset_config("cpu").setup()
    optimizer = build_optimizer(model, HEAD_RATES)
    set_learning_rate(optimizer, 1e-3)
    group_of = {id(p): g for g in optimizer.param_groups for p in g["params"]}
    assert sum(len(g["params"]) for g in optimizer.param_groups) == len(list(model.parameters())) == len(group_of)
    for name, param in model.named_parameters():
        expected = 20.0 if name.startswith("rotation_head.") else 10.0 if name.startswith("residual_head.") else 1.0
        assert group_of[id(param)]["lr_scale"] == expected, name
        assert group_of[id(param)]["lr"] == pytest.approx(1e-3 * expected), name


def test_without_scales_there_is_one_group_as_in_runs_made_before_them():
    optimizer = build_optimizer(preset_config("cpu").setup(), OptimConfig())
    assert len(optimizer.param_groups) == 1


def test_a_run_with_head_rates_resumes_exactly(tmp_path, frames):  # noqa: F811
    config, source = small_run(frames, steps=4, optim=HEAD_RATES)
    straight = Trainer(config, preset_config("cpu"), source, tmp_path / "straight", CPU, show_progress=False)
    straight.run()
    Trainer(dataclasses.replace(config, steps=2), preset_config("cpu"), source, tmp_path / "split", CPU,
            show_progress=False).run()
    resumed = Trainer(config, preset_config("cpu"), source, tmp_path / "split", CPU, resume=True, show_progress=False)
    resumed.run()
    for name, value in straight.model.state_dict().items():
        assert torch.equal(value, resumed.model.state_dict()[name]), name
    rates = sorted(g["lr"] / g["lr_scale"] for g in resumed.optimizer.param_groups)
    assert rates[0] == pytest.approx(rates[-1])  # one schedule, scaled per head


@pytest.mark.parametrize("head_mask", ["ground_truth", "predicted"])
def test_the_pose_heads_see_the_points_their_setting_names(tmp_path, frames, head_mask):  # noqa: F811
    config, source = small_run(frames, steps=2, head_mask=head_mask)
    trainer = Trainer(config, preset_config("cpu"), source, tmp_path, CPU, show_progress=False)
    masks: list[bool] = []
    train_step = trainer._train_step

    def step(batch):
        seg = batch["seg"]

        def forward(points, category, object_mask=None):
            # Ground truth (the batch's own labels) or None: the segmentation head's mask, as at test time.
            assert object_mask is None or object_mask is seg
            masks.append(object_mask is not None)
            return trainer.model(points, category, object_mask=object_mask)

        trainer.ddp = forward
        return train_step(batch)

    trainer._train_step = step
    trainer.run()
    assert masks == [head_mask == "ground_truth"] * 2
