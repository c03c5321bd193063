"""Gated promotion (shared/train/promotion.py): real checkpoints scored on rendered validation frames; a worse
candidate is held back, one at least as good is promoted, the record survives a restart, and the status
line of ``fsnet up`` shows it."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from fsnet.shared.data.crop import CropConfig
from fsnet.shared.default_model import DEFAULT_MODEL_DIR
from fsnet.shared.messages import REAL275_INTRINSICS, FrameMeta, ObjectAnnotation, PoseEstimate, TimingMs, object_pose
from fsnet.shared.model.checkpoint import save_model
from fsnet.shared.model.presets import preset_config
from fsnet.shared.pipeline.status import PipelineStatus
from fsnet.shared.train.promotion import PromotionGate
from fsnet.shared.train.promotion_log import PromotionDecision, read_decisions, record_decision, resumed_served_score
from fsnet.shared.train.validation import Validator


@pytest.fixture(scope="module")
def validator(tmp_path_factory) -> Validator:
    out = tmp_path_factory.mktemp("gate") / "val"
    result = subprocess.run([sys.executable, "-m", "fsnet.services", "dataset", "--out", str(out), "--split", "test",
                             "--scenes", "3", "--frames-per-scene", "1", "--seed", "11"],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    return Validator.from_folder(out, CropConfig(n_points=preset_config("cpu").n_points), n_objects=24)


@pytest.fixture(scope="module")
def random_model(tmp_path_factory) -> Path:
    torch.manual_seed(0)
    return save_model(tmp_path_factory.mktemp("random") / "model", preset_config("cpu").setup(), step=0)


@pytest.mark.slow
def test_a_worse_candidate_is_held_back_and_one_as_good_is_promoted(validator, random_model, tmp_path):
    gate = PromotionGate(validator, tmp_path)
    gate.served_score = served = gate.score(DEFAULT_MODEL_DIR)
    worse = gate.consider(random_model, step=10)
    assert not worse.promoted and worse.score > served and gate.served_score == served
    same = shutil.copytree(DEFAULT_MODEL_DIR, tmp_path / "copy")
    equal = gate.consider(same, step=20)
    assert equal.promoted and equal.score == pytest.approx(served) and equal.served_score == served
    assert [(d.step, d.promoted) for d in read_decisions(tmp_path)] == [(10, False), (20, True)]
    # The promoted model is kept where no pruning reaches it; the held-back one never got there.
    assert (tmp_path / "promoted" / "model.safetensors").read_bytes() == (same / "model.safetensors").read_bytes()
    assert resumed_served_score(tmp_path, validator.fingerprint) == pytest.approx(equal.score, abs=1e-5)
    assert resumed_served_score(tmp_path, "another-set") is None  # scores of another set are no bar


@pytest.mark.slow
def test_a_better_candidate_is_promoted_and_raises_the_bar(validator, random_model, tmp_path):
    gate = PromotionGate(validator, tmp_path)
    gate.served_score = gate.score(random_model)
    better = gate.consider(DEFAULT_MODEL_DIR, step=5)
    assert better.promoted and better.score < better.served_score
    assert gate.served_score == better.score
    assert not gate.consider(random_model, step=6).promoted  # the bar is now the better model's score


@pytest.mark.slow
def test_without_a_baseline_the_first_candidate_is_promoted(validator, random_model, tmp_path):
    first = PromotionGate(validator, tmp_path).consider(random_model, step=1)
    assert first.promoted and first.served_score is None


def test_a_restart_keeps_the_bar_of_its_gate_set(tmp_path):
    def decide(step, score, bar, promoted):
        record_decision(tmp_path, PromotionDecision(step, score, bar, promoted, gate_set="set-a"))

    decide(50, 9.0, 7.5, False)
    assert resumed_served_score(tmp_path, "set-a") == 7.5  # nothing promoted yet: the baseline's bar
    decide(100, 7.0, 7.5, True)
    decide(150, 7.9, 7.0, False)
    assert resumed_served_score(tmp_path, "set-a") == 7.0
    assert resumed_served_score(tmp_path, "set-b") is None
    with open(tmp_path / "promotion.csv", "a") as f:
        f.write("200,6.5")  # a row cut short by a kill is not a decision
    assert [d.step for d in read_decisions(tmp_path)] == [50, 100, 150]


def test_a_promotion_file_older_than_the_gate_set_column_still_reads(tmp_path):
    (tmp_path / "promotion.csv").write_text("step,score,served_score,promoted\n100,7.000000,7.500000,1\n")
    assert read_decisions(tmp_path) == [PromotionDecision(100, 7.0, 7.5, True, gate_set="")]
    assert resumed_served_score(tmp_path, "set-a") is None


@pytest.mark.slow
def test_the_gate_set_fingerprint_names_the_samples(validator):
    assert Validator(validator.samples).fingerprint == validator.fingerprint
    assert Validator(validator.samples[:-1]).fingerprint != validator.fingerprint


def test_the_status_line_shows_the_served_and_the_candidate_scores(tmp_path):
    assert "gate" not in PipelineStatus(run_dir=tmp_path).snapshot().line()
    record_decision(tmp_path, PromotionDecision(step=100, score=7.0, served_score=7.5, promoted=True))
    record_decision(tmp_path, PromotionDecision(step=150, score=7.9, served_score=7.0, promoted=False))
    line = PipelineStatus(run_dir=tmp_path).snapshot().line()
    assert line.endswith("| gate: served 7.00, candidate step 150 7.90 held back"), line


@pytest.mark.slow
def test_scoring_leaves_the_training_random_stream_alone(validator, random_model, tmp_path):
    """Building the scored network must not draw from the generator training draws its pooling from."""
    torch.manual_seed(123)
    before = torch.get_rng_state()
    PromotionGate(validator, tmp_path).score(random_model)
    assert torch.equal(torch.get_rng_state(), before)


def test_status_matches_detector_poses_to_the_ground_truth_by_their_boxes():
    status = PipelineStatus()
    truth = [ObjectAnnotation(instance_id=i, category="mug", mesh_id="procedural/mug/0", rotation=np.eye(3).tolist(),
                              translation_m=[0.0, 0.0, 1.0], size_m=[0.1, 0.1, 0.1], bbox_xyxy=box,
                              visible_fraction=1.0, visible_pixels=100)
             for i, box in ((1, [0.0, 0.0, 10.0, 10.0]), (2, [50.0, 50.0, 60.0, 60.0]))]
    status.on_frame(FrameMeta(source_id="cam", seq=4, stamp_ns=0, intrinsics=REAL275_INTRINSICS, objects=truth))
    turned = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # 90° about X: an error of 90°
    poses = [object_pose("mug", 0.9, [50.0, 50.0, 60.0, 61.0], turned, np.array([0.0, 0.0, 1.01]),
                         np.full(3, 0.1)),  # detected (no instance id): matched to object 2 by its box
             object_pose("mug", 0.8, [200.0, 200.0, 210.0, 210.0], np.eye(3), np.zeros(3), np.full(3, 0.1))]
    status.on_pose(PoseEstimate(model_version="v", camera_id="cam", frame_id="f", stamp_ns=0, source_seq=4,
                                objects=poses, timing_ms=TimingMs(decode=0, model=0, total=0)))
    snap = status.snapshot()
    assert snap.matched_objects == 1, "the false positive is not scored"
    assert snap.rot_err_deg == pytest.approx(90.0) and snap.trans_err_cm == pytest.approx(1.0)
