"""`fsnet train` as a process: from a BOP folder, from a live `fsnet render` stream, and under torchrun."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from fsnet.shared.default_model import DEFAULT_MODEL_DIR
from fsnet.shared.model.checkpoint import load_model
from fsnet.shared.train.checkpoint import latest_checkpoint
from fsnet.shared.train.metrics import MetricsLog
from fsnet.shared.train.promotion_log import read_decisions

FSNET = [sys.executable, "-m", "fsnet.services"]
SMALL_CAMERA = ["--width", "320", "--height", "240", "--fx", "300", "--fy", "300", "--cx", "159.5", "--cy", "119.5"]


def run(args: list[str], timeout: float = 300, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(args, capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, "PYOPENGL_PLATFORM": "egl"}, **kw)


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("bop") / "train"
    result = run([*FSNET, "dataset", "--out", str(out), "--scenes", "2", "--frames-per-scene", "2", "--seed", "5",
                  *SMALL_CAMERA])
    assert result.returncode == 0, result.stderr[-2000:]
    return out


@pytest.mark.slow
def test_train_on_a_bop_folder_then_resume(tiny_dataset, tmp_path):
    out = tmp_path / "run"
    common = [*FSNET, "train", "--data", str(tiny_dataset), "--out", str(out), "--batch-size", "4",
              "--checkpoint-every", "2", "--torch-threads", "1"]
    first = run([*common, "--steps", "2"])
    assert first.returncode == 0, first.stderr[-2000:]
    second = run([*common, "--steps", "4", "--resume"])
    assert second.returncode == 0, second.stderr[-2000:]
    assert "resumed" in second.stderr and latest_checkpoint(out).name == "step-000004"
    assert [r["step"] for r in MetricsLog(out).read()] == [2, 4]  # every 10 steps and the last
    assert load_model(latest_checkpoint(out), expected_preset="cpu") is not None
    refused = run([*common, "--steps", "6", "--resume", "--preset", "paper"])
    assert refused.returncode == 3 and "'cpu' model, not 'paper'" in refused.stderr


def test_bad_settings_fail_at_start_up_with_one_line(tmp_path):
    result = run([*FSNET, "train", "--data", str(tmp_path / "missing")], timeout=60)
    assert result.returncode == 2
    assert result.stderr.strip().count("\n") == 0 and "does not exist" in result.stderr
    result = run([*FSNET, "train"], timeout=60)
    assert result.returncode == 2 and "no training data" in result.stderr


def test_an_empty_stream_times_out_clearly(tmp_path, free_port):
    result = run([*FSNET, "train", "--subscribe", "fsnet/frames/**", "--zenoh-listen", f"tcp/127.0.0.1:{free_port}",
                  "--stream-timeout-s", "2", "--out", str(tmp_path / "run")], timeout=120)
    assert result.returncode == 3 and "is a frame source running" in result.stderr


@pytest.mark.slow
def test_train_from_a_live_render_stream(tmp_path, free_port):
    endpoint = f"tcp/127.0.0.1:{free_port}"
    out = tmp_path / "run"
    trainer = subprocess.Popen([*FSNET, "train", "--subscribe", "fsnet/frames/**", "--zenoh-listen", endpoint,
                                "--out", str(out), "--steps", "3", "--batch-size", "4", "--checkpoint-every", "3",
                                "--torch-threads", "1", "--stream-timeout-s", "120"],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        render = run([*FSNET, "render", "--source", "test-render", "--frames", "6", "--fps", "0", "--seed", "3",
                      "--zenoh-connect", endpoint, *SMALL_CAMERA])
        assert render.returncode == 0, render.stderr[-2000:]
        output, _ = trainer.communicate(timeout=300)
    finally:
        if trainer.poll() is None:
            trainer.kill()
    assert trainer.returncode == 0, output[-2000:]
    rows = MetricsLog(out).read()
    assert rows[-1]["step"] == 3 and rows[-1]["frames_added"] >= 1
    assert latest_checkpoint(out).name == "step-000003"


@pytest.mark.slow
def test_two_cpu_ranks_with_torchrun(tiny_dataset, tmp_path):
    out = tmp_path / "ddp"
    result = run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "2",
                  "-m", "fsnet.services", "train", "--data", str(tiny_dataset), "--out", str(out), "--steps", "3",
                  "--batch-size", "2", "--checkpoint-every", "3", "--device", "cpu", "--torch-threads", "1"],
                 timeout=400)
    assert result.returncode == 0, result.stderr[-3000:]
    assert [r["step"] for r in MetricsLog(out).read()] == [3]  # rank 0 alone logs
    state = json.loads((latest_checkpoint(out) / "train_state.json").read_text())
    assert state["step"] == 3


@pytest.mark.slow
def test_eval_of_the_shipped_model_writes_a_report(tiny_dataset, tmp_path):
    """`fsnet eval` end to end, without overlays, with test-time averaging (recorded in the report)."""
    out = tmp_path / "eval"
    result = run([*FSNET, "eval", "--checkpoint", "default", "--data", str(tiny_dataset), "--out", str(out),
                  "--overlays", "0", "--draws-per-object", "2"])
    assert result.returncode == 0, result.stderr[-2000:]
    assert "IoU50" in (out / "metrics.md").read_text() and not (out / "overlays").exists()
    assert json.loads((out / "run.json").read_text())["draws_per_object"] == 2
    assert json.loads((out / "metrics.json").read_text())["n_objects"] > 0


@pytest.mark.slow
def test_the_gate_holds_back_checkpoints_worse_than_the_served_model(tiny_dataset, tmp_path):
    """Two steps from scratch cannot match the shipped model: both checkpoints are written, neither promoted."""
    out = tmp_path / "gated"
    result = run([*FSNET, "train", "--data", str(tiny_dataset), "--out", str(out), "--batch-size", "4", "--steps", "2",
                  "--checkpoint-every", "1", "--torch-threads", "1", "--gate-data", str(tiny_dataset),
                  "--gate-baseline", str(DEFAULT_MODEL_DIR), "--gate-objects", "16"])
    assert result.returncode == 0, result.stderr[-2000:]
    decisions = read_decisions(out)
    assert [(d.step, d.promoted) for d in decisions] == [(1, False), (2, False)]
    assert all(d.score > d.served_score for d in decisions) and decisions[0].served_score == decisions[1].served_score
    assert "the served model" in result.stderr and result.stderr.count("held back") == 2
    assert latest_checkpoint(out).name == "step-000002"


@pytest.mark.slow
def test_a_resumed_run_on_another_gate_set_scores_its_served_model_afresh(tiny_dataset, tmp_path):
    """Scores of one validation set are no bar on another: resumed with a new set, the gate scores the run's
    promoted model on it before judging the next candidate."""
    out = tmp_path / "gated"
    common = ["train", "--data", str(tiny_dataset), "--out", str(out), "--batch-size", "4", "--checkpoint-every", "1",
              "--torch-threads", "1", "--gate-data", str(tiny_dataset)]
    first = run([*FSNET, *common, "--steps", "1", "--gate-objects", "16"])
    assert first.returncode == 0, first.stderr[-2000:]
    resumed = run([*FSNET, *common, "--steps", "2", "--gate-objects", "2", "--resume"])
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert f"the served model {out / 'promoted'} scores" in resumed.stderr
    first_set, second_set = read_decisions(out)
    assert first_set.promoted and first_set.served_score is None  # no baseline: the first candidate
    assert second_set.gate_set != first_set.gate_set and second_set.served_score is not None
    assert second_set.served_score != pytest.approx(first_set.score)  # the same model, scored on the new set


def test_fine_tuning_starts_at_the_third_stage_of_the_schedule(tiny_dataset, clean_fsnet_env):
    from fsnet.services.train.service import build_configs
    from fsnet.services.train.settings import TrainSettings

    scratch, _ = build_configs(TrainSettings(data=[tiny_dataset]))
    tuned, _ = build_configs(TrainSettings(data=[tiny_dataset], init_from=DEFAULT_MODEL_DIR))
    assert tuned.optim.lr == pytest.approx(scratch.optim.lr * scratch.optim.lr_decay ** 2)
    given, _ = build_configs(TrainSettings(data=[tiny_dataset], init_from=DEFAULT_MODEL_DIR, lr=0.01))
    assert given.optim.lr == 0.01
