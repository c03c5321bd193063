"""The detector's second stage: depth crops, re-scoring, two-stage folders and the classifier's training."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from fsnet.shared.bop import read_bop_frames
from fsnet.shared.categories import CATEGORIES
from fsnet.shared.detection.checkpoint import DetectorCheckpointError, load_detector, save_detector
from fsnet.shared.detection.classifier import (
    CLASSIFIER_ATTRIBUTE,
    attach_classifier,
    crop_probabilities,
    inference_classifier,
    rescore,
    worth_classifying,
)
from fsnet.shared.detection.classifier_train import MINED_FILE, CropClassifierTrainer
from fsnet.shared.detection.config import (
    CropClassifierConfig,
    CropClassifierTrainConfig,
    DetectorConfig,
    DetectorTrainConfig,
)
from fsnet.shared.detection.crops import depth_crops
from fsnet.shared.detection.detector import Detector
from fsnet.shared.detection.metrics import box_iou_xyxy
from fsnet.shared.detection.model import build_detector
from fsnet.shared.detection.train import DetectorTrainer
from fsnet.shared.train.loop import RunExistsError
from tests.datasets import write_tiny_dataset
from tests.shared.test_detection import NO_AUGMENT

CROPS = CropClassifierConfig(side_px=32)
MIN_PIXELS = 16  # the tiny frames are 160 x 120


# --- crops ------------------------------------------------------------------------------------------
def _naive_crop_depth(depth: np.ndarray, square: tuple[float, float, float, float], side: int) -> np.ndarray:
    """roi_align's definition for a depth that is linear in the pixel indices: with two samples per bin and
    axis placed symmetrically, each bin's average is the value at its centre; pixel k's centre is at k + 0.5."""
    x1, y1, x2, y2 = square
    u = x1 + (np.arange(side) + 0.5) * (x2 - x1) / side - 0.5  # bin centres, in pixel indices
    v = y1 + (np.arange(side) + 0.5) * (y2 - y1) / side - 0.5
    a, bx, by = depth[0, 0], depth[0, 1] - depth[0, 0], depth[1, 0] - depth[0, 0]
    return a + bx * u[None, :] + by * v[:, None]


def test_a_crop_is_the_depth_relative_to_its_centre_with_its_size_in_metres():
    height, width, fx = 120, 160, 200.0
    ys, xs = np.mgrid[0:height, 0:width]
    depth = (0.8 + 0.002 * xs + 0.001 * ys).astype(np.float32)
    box = (40.0, 30.0, 80.0, 50.0)  # 40 x 20: the crop is the 50 x 50 square about (60, 40)
    crop = depth_crops(depth, np.array([box]), fx, CROPS)[0]
    assert crop.shape == (3, 32, 32) and crop.dtype == torch.float32
    want = _naive_crop_depth(depth, (35.0, 15.0, 85.0, 65.0), 32)
    central = np.sort(want[8:24, 8:24].ravel())
    reference = central[(len(central) - 1) // 2]  # the lower middle of an even count, as torch.nanmedian
    assert np.allclose(crop[0].numpy(), (want - reference) / CROPS.depth_scale_m, atol=1e-4)
    assert torch.equal(crop[1], torch.ones(32, 32))
    assert torch.allclose(crop[2], torch.full((32, 32), 50.0 * float(reference) / fx / CROPS.size_scale_m))


def test_missing_depth_and_the_image_edge_read_as_unmeasured_not_as_zero_depth():
    depth = np.full((120, 160), 1.0, np.float32)
    depth[:, 100:] = 0.0  # a strip without measurements
    # A box at the strip's edge and one half outside the image.
    crops = depth_crops(depth, np.array([[80.0, 40.0, 120.0, 80.0], [-20.0, 40.0, 20.0, 80.0]]), 200.0, CROPS)
    for crop in crops:
        measured = crop[1] > 0
        assert 0 < measured.float().mean() < 1
        assert torch.all(crop[0][measured].abs() < 1e-5), "measured pixels keep depth 1.0, not a blend with 0"
        assert torch.all(crop[0][~measured] == 0)
    assert torch.all(crops[0][1][:, -4:] == 0) and torch.all(crops[1][1][:, :4] == 0)
    nothing = depth_crops(np.zeros((120, 160), np.float32), np.array([[10.0, 10.0, 50.0, 50.0]]), 200.0, CROPS)[0]
    assert torch.all(nothing[:2] == 0) and torch.allclose(nothing[2], nothing[2][0, 0])  # 1 m reference
    assert depth_crops(depth, np.zeros((0, 4)), 200.0, CROPS).shape == (0, 3, 32, 32)


# --- re-scoring -------------------------------------------------------------------------------------
def _probabilities(rows: dict[int, dict[str, float]], n: int) -> torch.Tensor:
    p = torch.zeros((n, len(CATEGORIES) + 1))
    for i, row in rows.items():
        for name, value in row.items():
            p[i, len(CATEGORIES) if name == "background" else CATEGORIES.index(name)] = value
    return p


def test_rescoring_lets_the_classifier_settle_a_hedge_and_drop_background():
    boxes = torch.tensor([[10.0, 10, 50, 50], [11, 10, 50, 51], [100, 100, 130, 130]])
    scores = torch.tensor([0.45, 0.40, 0.48])
    labels = torch.tensor([CATEGORIES.index("mug"), CATEGORIES.index("can"), CATEGORIES.index("bowl")])
    # The first two are one object (IoU 0.95): the classifier says can. The third is a distractor.
    probs = _probabilities({0: {"can": 0.9, "mug": 0.05, "background": 0.05},
                            1: {"can": 0.9, "mug": 0.05, "background": 0.05},
                            2: {"bowl": 0.1, "background": 0.9}}, 3)
    out_boxes, out_scores, out_labels = rescore(boxes, scores, labels, probs, CropClassifierConfig())
    assert out_labels.tolist() == [labels[1], labels[2], labels[0]]
    assert torch.allclose(out_scores, torch.tensor([np.sqrt(0.45 * 0.9), np.sqrt(0.48 * 0.1), np.sqrt(0.45 * 0.05)],
                                                   dtype=torch.float32))
    assert torch.equal(out_boxes[0], boxes[1])


def test_only_boxes_that_can_reach_min_score_are_classified_and_they_score_as_among_all():
    generator = torch.Generator().manual_seed(0)
    corners = torch.rand((40, 2), generator=generator) * 200
    boxes = torch.cat([corners, corners + 20 + torch.rand((40, 2), generator=generator) * 40], dim=1)
    scores = torch.rand(40, generator=generator)
    labels = torch.randint(0, len(CATEGORIES), (40,), generator=generator)
    probs = torch.softmax(torch.randn((40, len(CATEGORIES) + 1), generator=generator), dim=1)
    config = CropClassifierConfig()
    all_boxes, all_scores, _ = rescore(boxes, scores, labels, probs, config)
    keep = worth_classifying(boxes, scores, 0.5, config)
    assert 0 < len(keep) < 40
    kept_boxes, kept_scores, _ = rescore(boxes[keep], scores[keep], labels[keep], probs[keep], config)
    passing = all_scores >= 0.5
    assert torch.equal(kept_boxes[kept_scores >= 0.5], all_boxes[passing])
    assert torch.equal(kept_scores[kept_scores >= 0.5], all_scores[passing])


# --- two-stage folders --------------------------------------------------------------------------------
def test_a_two_stage_folder_round_trips_and_needs_the_focal_length(tmp_path):
    config = DetectorConfig(max_side_px=96)
    model = build_detector(config)
    attach_classifier(model, CROPS)
    save_detector(tmp_path / "two", model, config, CROPS, step=1)
    loaded, description = load_detector(tmp_path / "two")
    assert description["classifier"] == CROPS.to_dict()
    for (name, a), (_, b) in zip(model.state_dict().items(), loaded.state_dict().items(), strict=True):
        assert torch.equal(a, b), name
    assert any(name.startswith(f"{CLASSIFIER_ATTRIBUTE}.") for name in loaded.state_dict())
    # Served through a copy with batch norm folded in, identical boxes cropped once: the same probabilities.
    classifier = getattr(loaded, CLASSIFIER_ATTRIBUTE).eval()
    depth = np.random.default_rng(0).uniform(0.5, 1.5, (120, 160)).astype(np.float32)
    boxes = torch.tensor([[10.0, 10, 60, 50], [70, 20, 150, 110], [10, 10, 60, 50]])
    with torch.inference_mode():
        plain = torch.softmax(classifier(depth_crops(depth, boxes, 200.0, CROPS)), dim=1)
        served = crop_probabilities(inference_classifier(classifier), depth, boxes, 200.0, CROPS)
    assert torch.allclose(served, plain, atol=1e-5) and torch.equal(served[0], served[2])
    detector = Detector.load(tmp_path / "two")
    assert detector.needs_focal_length
    depth = np.full((120, 160), 1.0, np.float32)
    with pytest.raises(ValueError, match="fx_px"):
        detector.detect(None, depth)
    found = detector.detect(None, depth, fx_px=200.0)
    assert [d.score for d in found] == sorted((d.score for d in found), reverse=True)
    detector.warm_up(48, 64)

    # A model.json whose classifier disagrees with the first stage, or weights without the classifier's.
    bad = json.loads((tmp_path / "two" / "model.json").read_text())
    bad["classifier"]["categories"] = ["mug"]
    (tmp_path / "two" / "model.json").write_text(json.dumps(bad))
    with pytest.raises(DetectorCheckpointError, match="categories"):
        load_detector(tmp_path / "two")
    save_detector(tmp_path / "one", build_detector(config), config, step=1)
    description = json.loads((tmp_path / "one" / "model.json").read_text())
    description["classifier"] = CROPS.to_dict()
    (tmp_path / "one" / "model.json").write_text(json.dumps(description))
    with pytest.raises(DetectorCheckpointError, match="do not fit"):
        load_detector(tmp_path / "one")


# --- training -----------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def first_stage(tmp_path_factory):
    """A tiny rendered set and a first stage that has learnt it (tests/shared/test_detection.py's recipe)."""
    root = tmp_path_factory.mktemp("classifier")
    data = write_tiny_dataset(root / "tiny", "train", scenes=4, views=2, seed=3)
    config = DetectorTrainConfig(steps=80, batch_size=8, lr=2e-3, warmup_steps=10, workers=0,
                                 min_visible_pixels=MIN_PIXELS, model=DetectorConfig(max_side_px=160),
                                 augment=NO_AUGMENT)
    DetectorTrainer(config, [data], root / "first", show_progress=False).run()
    return data, root / "first"


def _classifier_run(steps: int, **changes) -> CropClassifierTrainConfig:
    fields = dict(steps=steps, batch_frames=3, lr=3e-3, warmup_steps=2, workers=0, min_visible_pixels=MIN_PIXELS,
                  mine_min_score=0.05, checkpoint_every=1000, log_every=2, model=CROPS)
    return CropClassifierTrainConfig(**{**fields, **changes})


def test_the_classifier_learns_the_crops_of_a_tiny_set_and_resumes_exactly(first_stage, tmp_path):
    data, first = first_stage
    result = CropClassifierTrainer(_classifier_run(60), first, [data], tmp_path / "run", show_progress=False).run()
    assert result.step == 60 and result.last_checkpoint is not None
    rows = (tmp_path / "run" / "metrics.csv").read_text().splitlines()
    accuracy = [float(r.split(",")[2]) for r in rows[1:]]
    assert np.mean(accuracy[-5:]) >= 0.9 > np.mean(accuracy[:3]), accuracy
    assert (tmp_path / "run" / MINED_FILE).is_file()

    # The run folder is a two-stage detector; on its own frames it names what it finds.
    detector = Detector.load(tmp_path / "run")
    assert detector.classifier_config == CROPS
    frames = list(read_bop_frames(data))
    right = total = 0
    for frame in frames:
        found = detector.detect(None, frame.depth_m, fx_px=frame.meta.intrinsics.fx, min_score=0.1)
        for obj in frame.meta.objects:
            if obj.bbox_xyxy is not None and obj.visible_pixels >= MIN_PIXELS:
                total += 1
                right += any(d.category == obj.category and _iou(d.bbox_xyxy, obj.bbox_xyxy) >= 0.5 for d in found)
    assert right >= 0.8 * total, (right, total)

    whole, split = tmp_path / "whole", tmp_path / "split"
    CropClassifierTrainer(_classifier_run(4), first, [data], whole, show_progress=False).run()
    CropClassifierTrainer(_classifier_run(2), first, [data], split, show_progress=False).run()
    with pytest.raises(RunExistsError, match="another configuration"):
        CropClassifierTrainer(_classifier_run(4, lr=1e-3), first, [data], split, resume=True, show_progress=False)
    CropClassifierTrainer(_classifier_run(4), first, [data], split, resume=True, show_progress=False).run()
    a, _ = load_detector(whole)
    b, _ = load_detector(split)
    for (name, x), (_, y) in zip(a.state_dict().items(), b.state_dict().items(), strict=True):
        assert torch.equal(x, y), name


def test_a_second_stage_is_trained_over_a_first_stage_only(first_stage, tmp_path):
    data, first = first_stage
    CropClassifierTrainer(_classifier_run(1), first, [data], tmp_path / "run", show_progress=False).run()
    with pytest.raises(ValueError, match="already has a second stage"):
        CropClassifierTrainer(_classifier_run(1), tmp_path / "run", [data], tmp_path / "again", show_progress=False)


def _iou(a, b) -> float:
    return float(box_iou_xyxy(np.array([a]), np.array([b]))[0, 0])
