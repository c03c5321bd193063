"""The training loop on analytic frames: losses fall, checkpoints resume exactly, other presets are refused."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from fsnet.shared.data.replay import ReplayBuffer
from fsnet.shared.data.synthetic import table_scene
from fsnet.shared.messages.common import Intrinsics
from fsnet.shared.model.checkpoint import ModelCheckpointError, load_model
from fsnet.shared.model.presets import preset_config
from fsnet.shared.train.checkpoint import latest_checkpoint, load_checkpoint
from fsnet.shared.train.config import TrainConfig
from fsnet.shared.train.distributed import DistInfo
from fsnet.shared.train.loop import TRAIN_CONFIG_JSON, Trainer
from fsnet.shared.train.metrics import METRICS_CSV, MetricsLog
from fsnet.shared.train.presets import preset_train_defaults
from fsnet.shared.train.sources import BatchSource

INTRINSICS = Intrinsics(fx=300.0, fy=300.0, cx=159.5, cy=119.5, width=320, height=240)
CPU = DistInfo(rank=0, world_size=1, local_rank=0, device=torch.device("cpu"), backend=None)


@pytest.fixture(scope="module")
def frames():
    rng = np.random.default_rng(0)
    return [table_scene(INTRINSICS, rng, n_objects=3, seq=i, depth_noise_m=0.001) for i in range(6)]


def small_run(frames, steps: int, **overrides) -> tuple[TrainConfig, BatchSource]:
    model_config = preset_config("cpu")
    defaults = preset_train_defaults("cpu")
    sample = dataclasses.replace(defaults.sample, crop=dataclasses.replace(defaults.sample.crop,
                                                                           n_points=model_config.n_points))
    config = dataclasses.replace(defaults, steps=steps, batch_size=4, checkpoint_every=3, log_every=1,
                                 sample=sample, **overrides)
    source = BatchSource(ReplayBuffer(len(frames), config.sample))
    source.add_frames(frames)
    return config, source


def test_training_writes_metrics_checkpoints_and_plots(tmp_path, frames):
    config, source = small_run(frames, steps=7)
    trainer = Trainer(config, preset_config("cpu"), source, tmp_path, CPU, show_progress=False)
    result = trainer.run()
    assert result.step == 7 and not result.stopped_early
    assert result.last_checkpoint.step == 7 and latest_checkpoint(tmp_path).name == "step-000007"
    rows = MetricsLog(tmp_path).read()
    assert [r["step"] for r in rows] == list(range(1, 8))
    assert all(np.isfinite(r["loss"]) for r in rows)
    assert {"loss_seg", "loss_rot", "loss_trans", "loss_size", "loss_rec", "lr", "samples_per_s"} <= rows[0].keys()
    assert (tmp_path / "loss.png").stat().st_size > 1000
    assert (tmp_path / METRICS_CSV).exists()
    # The saved configs load back into the config that wrote them.
    assert TrainConfig.load(tmp_path / TRAIN_CONFIG_JSON) == config
    assert TrainConfig.from_dict(load_checkpoint(latest_checkpoint(tmp_path)).train_state["config"]) == config
    # What inference loads: the checkpoint's model directory rebuilds the same network.
    model = load_model(latest_checkpoint(tmp_path), expected_preset="cpu")
    for name, value in model.state_dict().items():
        assert torch.equal(value, trainer.model.state_dict()[name]), name


def test_resume_continues_exactly(tmp_path, frames):
    config, source = small_run(frames, steps=6)
    straight = Trainer(config, preset_config("cpu"), source, tmp_path / "straight", CPU, show_progress=False)
    straight.run()

    first = Trainer(dataclasses.replace(config, steps=3), preset_config("cpu"), source, tmp_path / "split", CPU,
                    show_progress=False)
    first.run()
    resumed = Trainer(config, preset_config("cpu"), source, tmp_path / "split", CPU, resume=True,
                      show_progress=False)
    assert resumed.step == 3
    resumed.run()
    for name, value in straight.model.state_dict().items():
        assert torch.equal(value, resumed.model.state_dict()[name]), f"{name} differs after resume"
    rows = MetricsLog(tmp_path / "split").read()
    assert [r["step"] for r in rows] == list(range(1, 7))  # no duplicated steps


def test_checkpoint_of_another_preset_is_refused(tmp_path, frames):
    config, source = small_run(frames, steps=1)
    Trainer(config, preset_config("cpu"), source, tmp_path, CPU, show_progress=False).run()
    with pytest.raises(ModelCheckpointError, match="'cpu' model, not 'paper'"):
        Trainer(config, preset_config("paper"), source, tmp_path, CPU, resume=True, show_progress=False)
    assert load_checkpoint(latest_checkpoint(tmp_path)).train_state["step"] == 1


@pytest.mark.slow
def test_loss_falls_on_a_small_fixed_set(tmp_path, frames):
    config, source = small_run(frames[:2], steps=60)
    config = dataclasses.replace(config, checkpoint_every=1000, log_every=5)
    trainer = Trainer(config, preset_config("cpu"), source, tmp_path, CPU, show_progress=False)
    trainer.run()
    rows = MetricsLog(tmp_path).read()
    first, last = np.mean([r["loss"] for r in rows[:2]]), np.mean([r["loss"] for r in rows[-2:]])
    assert last < 0.5 * first, f"loss {first:.3f} -> {last:.3f}"


def test_periodic_validation_writes_errors_per_category(tmp_path, frames):
    from fsnet.shared.data.samples import samples_from_frame
    from fsnet.shared.train.validation import VAL_CSV, Validator

    config, source = small_run(frames, steps=4)
    config = dataclasses.replace(config, val_every=2)
    samples = [s for f in frames[:2] for s in samples_from_frame(f, config.sample, np.random.default_rng(1))]
    trainer = Trainer(config, preset_config("cpu"), source, tmp_path, CPU, validator=Validator(samples),
                      show_progress=False)
    trainer.run()
    lines = (tmp_path / VAL_CSV).read_text().splitlines()
    header = lines[0].split(",")
    assert [row.split(",")[0] for row in lines[1:]] == ["2", "4"]
    assert {"rot_err_deg_mean", "trans_err_cm_mean", "size_err_cm_mean"} <= set(header)
    categories = {s.category for s in samples}
    assert all(f"rot_err_deg_{c}" in header for c in categories)
    values = dict(zip(header, lines[-1].split(","), strict=True))
    assert 0.0 <= float(values["rot_err_deg_mean"]) <= 180.0 and float(values["trans_err_cm_mean"]) >= 0.0
