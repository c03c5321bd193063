"""Hostile files (issue 12, findings 7 and 8): checkpoints past step 999 999, re-saves, full disks, and
output folders that hold someone else's files.

The trainer runs in-process on analytic frames; ``fsnet train`` and ``fsnet dataset`` run as the user
runs them (a process, and the CLI in-process), against real folders.
"""

from __future__ import annotations

import dataclasses
import errno
import json
import logging
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

import fsnet.shared.train.checkpoint as checkpoint_module
from fsnet.services.cli import app
from fsnet.shared.bop import layout
from fsnet.shared.bop.writer import DATASET_MARKER
from fsnet.shared.data.replay import ReplayBuffer
from fsnet.shared.data.synthetic import table_scene
from fsnet.shared.messages.common import Intrinsics
from fsnet.shared.model.presets import preset_config
from fsnet.shared.train.checkpoint import (
    CHECKPOINTS_DIR,
    LATEST,
    checkpoint_step,
    is_complete,
    latest_checkpoint,
    load_checkpoint,
    save_checkpoint,
    step_dirs,
)
from fsnet.shared.train.config import TrainConfig
from fsnet.shared.train.distributed import DistInfo
from fsnet.shared.train.loop import Trainer
from fsnet.shared.train.metrics import METRICS_CSV
from fsnet.shared.train.presets import preset_train_defaults
from fsnet.shared.train.sources import BatchSource

INTRINSICS = Intrinsics(fx=300.0, fy=300.0, cx=159.5, cy=119.5, width=320, height=240)
CPU = DistInfo(rank=0, world_size=1, local_rank=0, device=torch.device("cpu"), backend=None)
SMALL = ["--width", "160", "--height", "120"]


@pytest.fixture(scope="module")
def source() -> tuple[TrainConfig, BatchSource]:
    rng = np.random.default_rng(0)
    frames = [table_scene(INTRINSICS, rng, n_objects=3, seq=i, depth_noise_m=0.001) for i in range(4)]
    defaults = preset_train_defaults("cpu")
    crop = dataclasses.replace(defaults.sample.crop, n_points=preset_config("cpu").n_points)
    config = dataclasses.replace(defaults, batch_size=4, log_every=1, sample=dataclasses.replace(defaults.sample,
                                                                                                 crop=crop))
    batches = BatchSource(ReplayBuffer(len(frames), config.sample))
    batches.add_frames(frames)
    return config, batches


def trainer(source, run_dir: Path, resume: bool = False, **config) -> Trainer:
    base, batches = source
    return Trainer(dataclasses.replace(base, **config), preset_config("cpu"), batches, run_dir, CPU, resume=resume,
                   show_progress=False)


def snapshot(folder: Path) -> dict[str, tuple[bytes, int]]:
    """Every file under ``folder`` with its bytes and mtime, and every folder (as empty bytes)."""
    return {str(p.relative_to(folder)): (p.read_bytes() if p.is_file() else b"", p.stat().st_mtime_ns)
            for p in sorted(folder.rglob("*"))}


def test_checkpoints_past_step_one_million_order_by_number(source, tmp_path):
    """Finding 7: ``step-1000000`` sorted by name is older than ``step-999000``; pruning deleted the newest."""
    run = trainer(source, tmp_path, steps=2_000_000, keep_last=2)
    for step in (999_000, 1_000_000, 1_000_500):
        run.step = step
        assert run.checkpoint().step == step
    assert [p.name for p in step_dirs(tmp_path)] == ["step-1000000", "step-1000500"]
    assert (tmp_path / CHECKPOINTS_DIR / LATEST).read_text().strip() == "step-1000500"
    assert trainer(source, tmp_path, resume=True, steps=2_000_000).step == 1_000_500
    (tmp_path / CHECKPOINTS_DIR / LATEST).unlink()  # the fallback orders by number too
    assert latest_checkpoint(tmp_path).name == "step-1000500"
    assert [checkpoint_step(Path(n)) for n in ("step-000007", "step-1000500", "step-", ".step-000007.tmp-1")] == [
        7, 1_000_500, None, None]


def test_resaving_a_step_never_leaves_latest_without_a_complete_checkpoint(tmp_path, monkeypatch):
    """Finding 7: re-saving the same step removed the old folder before the new one was in place."""
    weights = {"w": torch.zeros(64, 64)}
    save_checkpoint(tmp_path, 10, weights, {"copy": "old"}, None, {}, keep_last=1)
    root = tmp_path / CHECKPOINTS_DIR
    real_replace = os.replace
    seen: list[str] = []

    def replace_then_check(src, dst):
        real_replace(src, dst)
        named = root / (root / LATEST).read_text().strip()  # what LATEST names itself, no fallback
        assert is_complete(named), f"after {Path(src).name} -> {Path(dst).name}, LATEST names {named.name}"
        seen.append(named.name)

    monkeypatch.setattr(checkpoint_module.os, "replace", replace_then_check)
    save_checkpoint(tmp_path, 10, {"w": torch.ones(64, 64)}, {"copy": "new"}, None, {}, keep_last=1)
    monkeypatch.undo()
    assert len(seen) >= 4 and seen[-1] == "step-000010"
    loaded = load_checkpoint(latest_checkpoint(tmp_path))
    assert loaded.model_json == {"copy": "new"} and torch.equal(loaded.model_state["w"], torch.ones(64, 64))
    assert sorted(p.name for p in root.iterdir()) == [LATEST, "step-000010"], "no folder left aside"


def test_a_failed_checkpoint_write_leaves_the_previous_one_and_no_temp_folder(tmp_path, monkeypatch):
    """Finding 8: a write failure during a checkpoint left an empty temp folder (and killed the trainer)."""
    save_checkpoint(tmp_path, 1, {"w": torch.zeros(4)}, {}, None, {})
    real_save = checkpoint_module._save_tensors

    def disk_full_after_the_weights(path: Path, tensors):
        real_save(path, tensors)  # the temp folder holds a file when the disk fills up
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(checkpoint_module, "_save_tensors", disk_full_after_the_weights)
    with pytest.raises(OSError, match="No space left"):
        save_checkpoint(tmp_path, 2, {"w": torch.ones(4)}, {}, None, {})
    root = tmp_path / CHECKPOINTS_DIR
    assert sorted(p.name for p in root.iterdir()) == [LATEST, "step-000001"]
    assert latest_checkpoint(tmp_path).name == "step-000001"


def test_training_goes_on_past_a_failed_checkpoint(source, tmp_path, monkeypatch, caplog):
    """Finding 8: a write failure during a checkpoint killed the trainer; now it is logged and counted."""
    real_save = checkpoint_module._save_tensors

    def disk_full_at_step_4(path: Path, tensors):
        if ".step-000004." in str(path):
            raise OSError(errno.ENOSPC, "No space left on device", str(path))
        real_save(path, tensors)

    monkeypatch.setattr(checkpoint_module, "_save_tensors", disk_full_at_step_4)
    with caplog.at_level(logging.ERROR, logger="fsnet.shared.train.loop"):
        result = trainer(source, tmp_path, steps=6, checkpoint_every=2).run()
    assert result.step == 6 and result.checkpoint_failures == 1 and result.final_saved
    assert [p.name for p in step_dirs(tmp_path)] == ["step-000002", "step-000006"]
    assert not list((tmp_path / CHECKPOINTS_DIR).glob(".*")), "no temporary folder left"
    assert any("checkpoint of step 4 not written" in r.getMessage() and "step-000002" in r.getMessage()
               for r in caplog.records)


@pytest.mark.parametrize("holds", [CHECKPOINTS_DIR, METRICS_CSV])
def test_fsnet_train_refuses_an_existing_run_without_resume(source, tmp_path, holds):
    """Finding 8: ``fsnet train`` into an existing run without ``--resume`` ended in a traceback, overwrote
    metrics.csv and left LATEST pointing at a deleted step."""
    out = tmp_path / "run"
    trainer(source, out, steps=2, checkpoint_every=2).run()
    if holds == METRICS_CSV:  # a run stopped before its first checkpoint holds its metrics alone
        shutil.rmtree(out / CHECKPOINTS_DIR)
    before = snapshot(out)
    data = tmp_path / "data"
    data.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith("FSNET_")}
    result = subprocess.run([sys.executable, "-m", "fsnet.services", "train", "--data", str(data), "--out", str(out),
                             "--steps", "4"], capture_output=True, text=True, timeout=120, env=env)
    assert result.returncode == 3, result.stderr[-2000:]
    assert result.stderr.strip() == (f"error: {out} already holds a run: pass --resume to continue it, "
                                     f"or choose a new --out")
    assert snapshot(out) == before, "the refused run changed files"


def test_fsnet_dataset_refuses_a_folder_it_did_not_write(tmp_path, clean_fsnet_env):
    """Finding 8: ``fsnet dataset --out`` adopted an existing folder and deleted scene-looking subfolders."""
    foreign = tmp_path / "photos"
    (foreign / "train" / "000001").mkdir(parents=True)
    (foreign / "train" / "000001" / "holiday.png").write_bytes(b"not ours")
    (foreign / "000002").mkdir()
    (foreign / "notes.txt").write_text("keep me\n")
    before = snapshot(foreign)
    result = CliRunner().invoke(app, ["dataset", "--out", str(foreign), "--scenes", "2", "--frames-per-scene", "1",
                                      *SMALL])
    assert result.exit_code == 2, result.output
    assert result.output.count("\n") == 1 and "Traceback" not in result.output
    assert (f"{foreign} is not empty and is not a dataset written by fsnet (no {DATASET_MARKER}): "
            f"choose a new or empty --out") in result.output
    assert snapshot(foreign) == before, "the refused dataset changed files"


def test_an_interrupted_fsnet_dataset_resumes(tmp_path, clean_fsnet_env):
    """Finding 8: the marker must not stop the resume of a dataset fsnet wrote, older ones included."""
    out = tmp_path / "data"
    args = ["dataset", "--out", str(out), "--scenes", "2", "--frames-per-scene", "1", "--seed", "3", *SMALL]
    assert CliRunner().invoke(app, args).exit_code == 0
    assert json.loads((out / DATASET_MARKER).read_text())["written_by"] == "fsnet"
    scene = layout.scene_dir(out, "train", 1)
    (scene / layout.SCENE_GT_JSON).unlink()  # on disk, an interrupted scene: its last file is missing
    resumed = CliRunner().invoke(app, args)
    assert resumed.exit_code == 0, resumed.output
    assert "1 scenes written (1 frames), 1 already complete" in resumed.output
    assert layout.is_complete(scene)
    (out / DATASET_MARKER).unlink()  # written before the marker existed: recognised by its split file
    again = CliRunner().invoke(app, args)
    assert again.exit_code == 0 and "0 scenes written" in again.output, again.output
    assert (out / DATASET_MARKER).is_file()
