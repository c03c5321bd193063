"""The detector stage: network, inputs, samples, randomisation, checkpoints and training on real renders."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

from fsnet.shared.bop import read_bop_frames
from fsnet.shared.categories import CATEGORIES
from fsnet.shared.data.steps import SampleKey, StepBatches
from fsnet.shared.default_model import DEFAULT_MODEL_DIR
from fsnet.shared.detection.augment import augment
from fsnet.shared.detection.checkpoint import DetectorCheckpointError, load_detector
from fsnet.shared.detection.config import DetectorAugmentConfig, DetectorConfig, DetectorTrainConfig
from fsnet.shared.detection.data import DetectionFrames, frame_targets, resize_to_network
from fsnet.shared.detection.detector import Detector
from fsnet.shared.detection.evaluate import evaluate_detector
from fsnet.shared.detection.model import build_detector, image_tensor
from fsnet.shared.detection.train import DetectorTrainer
from fsnet.shared.evaluation.run import DetectorRecord, evaluate_checkpoint, matched_to_ground_truth
from fsnet.shared.messages import (
    FrameMeta,
    ObjectAnnotation,
    PoseEstimate,
    TimingMs,
    failed_object_pose,
    make_frame,
)
from fsnet.shared.train.loop import RunExistsError
from tests.datasets import TINY_INTRINSICS as INTR
from tests.datasets import write_tiny_dataset

NO_AUGMENT = DetectorAugmentConfig(flip_probability=0, zoom=(1, 1), brightness=0, contrast=0, saturation=0, hue=0,
                                   noise_std=0, blur_probability=0, grayscale_probability=0, erase_probability=0,
                                   depth_dropout_probability=0, depth_scale=(1, 1))
MIN_PIXELS = 16  # the frames are 160 x 120: a quarter of the default's side


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """8 frames of 4 rendered scenes (real EGL, sensor noise), 160 x 120."""
    return write_tiny_dataset(tmp_path_factory.mktemp("detection") / "tiny", "train", scenes=4, views=2, seed=3)


def small_run(**changes) -> DetectorTrainConfig:
    fields = dict(steps=4, batch_size=2, lr=1e-3, warmup_steps=1, workers=0, min_visible_pixels=MIN_PIXELS,
                  model=DetectorConfig(max_side_px=96))
    return DetectorTrainConfig(**{**fields, **changes})


# --- configs and the network ------------------------------------------------------------------------
@pytest.mark.parametrize(("cls", "fields", "message"), [
    (DetectorConfig, {"fpn_channels": 48}, "multiple of 32"),
    (DetectorConfig, {"categories": ("mug", "mug")}, "distinct"),
    (DetectorConfig, {"input": "ir"}, "input must be one of"),
    (DetectorConfig, {"max_side_px": 10}, "max_side_px must be"),
    (DetectorAugmentConfig, {"zoom": (1.5, 1.0)}, "(min, max)"),
    (DetectorTrainConfig, {"batch_size": 0}, "batch_size must be"),
])
def test_configs_refuse_bad_values_by_name(cls, fields, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        cls(**fields)


def test_config_round_trips_through_json():
    config = DetectorTrainConfig(steps=12, model=DetectorConfig(input="depth", backbone="mobilenet_v3_large"))
    assert DetectorTrainConfig.from_json(config.to_json()) == config


def test_learning_rate_warms_up_then_follows_a_cosine():
    config = DetectorTrainConfig(steps=1100, lr=1e-3, warmup_steps=100, final_lr_fraction=0.1)
    assert config.lr_at(0) == pytest.approx(1e-5)
    assert config.lr_at(99) == pytest.approx(1e-3)
    assert config.lr_at(600) == pytest.approx(1e-4 + 0.9e-3 * 0.5)  # half way down the cosine
    assert config.lr_at(1100) == pytest.approx(1e-4)


def test_image_tensor_stacks_the_configured_channels_and_names_what_is_missing():
    rgb = np.full((4, 6, 3), 255, np.uint8)
    depth = np.full((4, 6), 0.8, np.float32)
    stacked = image_tensor(rgb, depth, DetectorConfig(input="rgbd"))
    assert stacked.shape == (4, 4, 6) and stacked.dtype == torch.float32
    assert torch.all(stacked[:3] == 1.0) and torch.allclose(stacked[3], torch.tensor(0.8))
    assert image_tensor(None, depth, DetectorConfig(input="depth")).shape == (1, 4, 6)
    with pytest.raises(ValueError, match="needs depth_m"):
        image_tensor(rgb, None, DetectorConfig(input="rgbd"))
    with pytest.raises(ValueError, match="needs rgb"):
        image_tensor(rgb[..., 0], depth, DetectorConfig(input="rgb"))
    with pytest.raises(ValueError, match="differ in size"):
        image_tensor(rgb, depth[:3], DetectorConfig(input="rgbd"))


@pytest.mark.parametrize("input_kind", ["rgb", "depth", "rgbd"])
@pytest.mark.parametrize(("height", "width"), [(120, 160), (160, 90)])
def test_network_reads_any_frame_at_its_longer_side_and_answers_in_frame_pixels(input_kind, height, width):
    config = DetectorConfig(input=input_kind, max_side_px=96, score_threshold=0.0)
    torch.manual_seed(0)
    model = build_detector(config).eval()
    image = torch.rand(config.in_channels, height, width)
    with torch.inference_mode():
        batch, _ = model.transform([image])
        out = model([image])[0]
    assert max(batch.image_sizes[0]) == 96
    assert out["boxes"].shape[1] == 4 and len(out["boxes"]) > 0  # score 0: every candidate passes
    assert out["boxes"][:, 2].max() <= width and out["boxes"][:, 3].max() <= height
    assert set(out["labels"].tolist()) <= set(range(len(CATEGORIES)))


def test_samples_are_resized_exactly_as_the_network_resizes():
    config = DetectorConfig(input="rgbd", max_side_px=96)
    model = build_detector(config).eval()
    image = torch.rand(4, 120, 160)
    ours, (sy, sx) = resize_to_network(image, config)
    with torch.inference_mode():
        batch, _ = model.transform([image])
    h, w = batch.image_sizes[0]
    assert ours.shape[1:] == (h, w) and (sy, sx) == (h / 120, w / 160)
    mean = torch.tensor([*config.rgb_mean, config.depth_mean_m])[:, None, None]
    std = torch.tensor([*config.rgb_std, config.depth_std_m])[:, None, None]
    assert torch.allclose(batch.tensors[0, :, :h, :w] * std + mean, ours, atol=1e-5)


# --- randomisation ----------------------------------------------------------------------------------
def painted(box: torch.Tensor, height: int = 120, width: int = 160) -> torch.Tensor:
    """A depth image that is 1 m inside ``box`` (4,) and 0 elsewhere."""
    depth = torch.zeros(1, height, width)
    x1, y1, x2, y2 = box.round().int().tolist()
    depth[0, y1:y2, x1:x2] = 1.0
    return depth


def test_zoom_and_flip_move_each_box_with_its_pixels():
    boxes = torch.tensor([[10.0, 12.0, 50.0, 60.0], [90.0, 30.0, 150.0, 100.0]])
    config = DetectorAugmentConfig(zoom=(0.6, 1.6), flip_probability=0.5, depth_scale=(1, 1),
                                   depth_dropout_probability=0, erase_probability=0)
    checked = 0
    for seed in range(40):
        for box in boxes:  # one object per image, so that interpolated edges never mix two objects
            image, moved, _ = augment(painted(box), box[None], torch.tensor([0]), "depth", config,
                                      torch.Generator().manual_seed(seed))
            assert image.shape == (1, 120, 160)
            ys, xs = torch.nonzero(image[0] >= 0.5, as_tuple=True)  # pixels at least half inside
            if len(moved) == 0:  # mostly cut away: test_boxes_zoomed_out_of_view_lose_their_labels
                continue
            found = torch.tensor([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1], dtype=torch.float32)
            assert torch.allclose(moved[0], found, atol=1.5), f"seed {seed}: {moved[0].tolist()} vs {found.tolist()}"
            checked += 1
    assert checked >= 60, "most boxes stay in view"


def test_boxes_zoomed_out_of_view_lose_their_labels():
    boxes = torch.tensor([[0.0, 0.0, 8.0, 8.0], [70.0, 50.0, 90.0, 70.0]])  # a corner box and a central one
    config = DetectorAugmentConfig(zoom=(3.0, 3.0), flip_probability=0)
    kept_corner = []
    for seed in range(20):
        _, moved, labels = augment(torch.rand(1, 120, 160), boxes, torch.tensor([1, 2]), "depth", config,
                                   torch.Generator().manual_seed(seed))
        assert len(moved) == len(labels)
        kept_corner.append(1 in labels.tolist())
    assert not all(kept_corner), "a 3x zoom about a random centre must cut the corner box out at least once"


def test_augmentation_is_a_function_of_its_seed():
    image = torch.rand(4, 60, 80)
    before = image.clone()
    boxes = torch.tensor([[5.0, 5.0, 40.0, 30.0]])
    runs = [augment(image, boxes, torch.tensor([3]), "rgbd", DetectorAugmentConfig(), torch.Generator().manual_seed(s))
            for s in (7, 7, 8)]
    assert torch.equal(runs[0][0], runs[1][0]) and torch.equal(runs[0][1], runs[1][1])
    assert not torch.equal(runs[0][0], runs[2][0])
    assert torch.equal(image, before), "the input is not changed in place"


# --- samples from disk ------------------------------------------------------------------------------
def test_step_batches_resume_where_they_stopped_and_cover_every_frame_each_epoch():
    whole = list(StepBatches(n_frames=10, batch_size=4, steps=10, seed=3))
    resumed = list(StepBatches(n_frames=10, batch_size=4, steps=10, seed=3, start_step=6))
    assert resumed == whole[6:]
    positions = [k for batch in whole for k in batch]
    assert sorted(k.frame for k in positions[:10]) == list(range(10))
    assert len({k.augment_seed for k in positions}) == len(positions)
    assert list(StepBatches(10, 4, 10, seed=4))[0] != whole[0]


def test_frame_targets_label_annotated_objects_and_count_the_tiny_ones(tiny):
    frames = list(read_bop_frames(tiny))
    config = DetectorConfig()
    labelled = skipped = 0
    for frame in frames:
        target, small = frame_targets(frame, config, MIN_PIXELS)
        visible = [o for o in frame.meta.objects if o.bbox_xyxy is not None and o.visible_pixels >= MIN_PIXELS]
        assert target["labels"].tolist() == [CATEGORIES.index(o.category) for o in visible]
        assert target["boxes"].tolist() == [list(o.bbox_xyxy) for o in visible]
        assert small == len(frame.meta.objects) - len(visible)
        labelled, skipped = labelled + len(visible), skipped + small
    assert labelled >= 8


def test_dataset_samples_are_scaled_to_the_network(tiny):
    frames = DetectionFrames([tiny], small_run())
    image, target, _ = frames[SampleKey(0, None)]
    frame = frames.frame(0)
    assert image.shape == (small_run().model.in_channels, 72, 96)  # 160 x 120 read at a longer side of 96
    want, _ = frame_targets(frame, DetectorConfig(), MIN_PIXELS)
    assert torch.allclose(target["boxes"], want["boxes"] * 0.6, atol=1e-4)


def test_only_a_detector_that_reads_colour_decodes_it(tiny):
    depth = DetectionFrames([tiny], small_run())
    rgbd = DetectionFrames([tiny], small_run(model=DetectorConfig(max_side_px=96, input="rgbd")))
    assert depth.frame(0).rgb.strides[:2] == (0, 0)  # never decoded: a black view of three bytes
    assert rgbd.frame(0).rgb.any()
    # The depth channel and the labels are the same whether colour was read or not.
    key = SampleKey(1, augment_seed=None)
    (image, target, _), (image_rgbd, target_rgbd, _) = depth[key], rgbd[key]
    assert torch.equal(image[0], image_rgbd[3]) and torch.equal(target["boxes"], target_rgbd["boxes"])


# --- checkpoints ------------------------------------------------------------------------------------
def test_a_trained_detector_resumes_exactly_and_loads_by_folder(tiny, tmp_path):
    whole, split = tmp_path / "whole", tmp_path / "split"
    torch.manual_seed(123)  # the trainer seeds the weights itself: the global state must not matter
    DetectorTrainer(small_run(steps=4), [tiny], whole, show_progress=False).run()
    DetectorTrainer(small_run(steps=2), [tiny], split, show_progress=False).run()
    with pytest.raises(RunExistsError, match="--resume"):
        DetectorTrainer(small_run(steps=4), [tiny], split, show_progress=False)
    with pytest.raises(RunExistsError, match="another configuration"):
        DetectorTrainer(small_run(steps=4, lr=2e-3), [tiny], split, resume=True, show_progress=False)
    DetectorTrainer(small_run(steps=4), [tiny], split, resume=True, show_progress=False).run()
    a, _ = load_detector(whole)
    b, description = load_detector(split / "checkpoints" / "step-000004")
    for (name, x), (_, y) in zip(a.state_dict().items(), b.state_dict().items(), strict=True):
        assert torch.equal(x, y), name
    assert description["kind"] == "detector" and description["metadata"]["step"] == 4
    rows = (split / "metrics.csv").read_text().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == ["2", "4"], "each part logs its last step once"


def test_loading_refuses_what_is_not_this_detector(tiny, tmp_path):
    DetectorTrainer(small_run(steps=1), [tiny], tmp_path / "run", show_progress=False).run()
    good = tmp_path / "run" / "checkpoints" / "step-000001"
    cases = {}
    pose = tmp_path / "pose"
    pose.mkdir()
    shutil.copy(good / "model.safetensors", pose)
    (pose / "model.json").write_text(json.dumps({"format": "fsnet-model", "config": {}}))
    cases[pose] = "describes a pose model"
    future = tmp_path / "future"
    shutil.copytree(good, future)
    description = json.loads((good / "model.json").read_text())
    (future / "model.json").write_text(json.dumps({**description, "format_version": 99}))
    cases[future] = "version 99"
    wider = tmp_path / "wider"
    shutil.copytree(good, wider)
    (wider / "model.json").write_text(json.dumps({**description, "config": {**description["config"],
                                                                           "fpn_channels": 128}}))
    cases[wider] = "do not fit the network"
    broken = tmp_path / "broken"
    shutil.copytree(good, broken)
    (broken / "model.json").write_text("{not json")
    cases[broken] = "not JSON"
    truncated = tmp_path / "truncated"
    shutil.copytree(good, truncated)
    (truncated / "model.safetensors").write_bytes((good / "model.safetensors").read_bytes()[:100])
    cases[truncated] = "unreadable safetensors"
    cases[tmp_path / "missing"] = "is not a detector folder"
    for folder, message in cases.items():
        with pytest.raises(DetectorCheckpointError, match=message):
            load_detector(folder)


# --- training ---------------------------------------------------------------------------------------
def test_training_overfits_a_tiny_rendered_set(tiny, tmp_path):
    config = DetectorTrainConfig(steps=80, batch_size=8, lr=2e-3, warmup_steps=10, workers=0,
                                 min_visible_pixels=MIN_PIXELS, model=DetectorConfig(max_side_px=160),
                                 augment=NO_AUGMENT)
    result = DetectorTrainer(config, [tiny], tmp_path / "run", show_progress=False).run()
    assert result.step == 80 and result.last_checkpoint is not None
    detector = Detector.load(tmp_path / "run")
    frames = list(read_bop_frames(tiny))
    for frame in frames:
        found = detector.detect(frame.rgb, frame.depth_m)
        assert [d.score for d in found] == sorted((d.score for d in found), reverse=True)
    ap = evaluate_detector(detector, frames, min_visible_pixels=MIN_PIXELS)
    assert ap.mean_ap50 >= 90, ap
    assert sum(c.num_gt for c in ap.per_category.values()) == sum(
        o.bbox_xyxy is not None and o.visible_pixels >= MIN_PIXELS for f in frames for o in f.meta.objects)
    top = detector.detect(frame.rgb, frame.depth_m, min_score=0.5, max_objects=1)
    assert len(top) <= 1 and all(d.score >= 0.5 for d in top)
    # fsnet eval --boxes detector: the detector's AP beside the poses its boxes give, matched NOCS-style.
    by_gt, _ = evaluate_checkpoint(DEFAULT_MODEL_DIR, tiny, tmp_path / "gt", progress=False, n_overlays=0)
    by_detector, _ = evaluate_checkpoint(DEFAULT_MODEL_DIR, tiny, tmp_path / "det", boxes="detector",
                                         detector=tmp_path / "run", progress=False, n_overlays=0)
    detection = by_detector["detection"]
    assert detection["mean_ap50"] >= 90 and detection["false_positives"] <= 2
    visible = sum(o.bbox_xyxy is not None for f in frames for o in f.meta.objects)
    assert by_detector["n_objects"] == visible, "every visible object is scored, found or not"
    assert "## 2D detector" in (tmp_path / "det" / "metrics.md").read_text()
    gt_acc, det_acc = by_gt["mean"]["accuracy"]["iou25"], by_detector["mean"]["accuracy"]["iou25"]
    assert det_acc >= gt_acc - 0.2, (gt_acc, det_acc)


def test_detector_poses_are_matched_to_ground_truth_greedily_by_score():
    shape = (INTR.height, INTR.width)
    boxes = {1: [10.0, 10.0, 50.0, 50.0], 2: [80.0, 20.0, 120.0, 70.0], 3: [130.0, 60.0, 150.0, 90.0]}
    objects = [ObjectAnnotation(instance_id=i, category=c, mesh_id=f"procedural/{c}/0", rotation=np.eye(3).tolist(),
                                translation_m=[0, 0, 1], size_m=[0.1, 0.1, 0.1], bbox_xyxy=boxes[i],
                                visible_fraction=1.0, visible_pixels=400)
               for i, c in ((1, "mug"), (2, "can"), (3, "bowl"))]
    meta = FrameMeta(source_id="r", seq=0, stamp_ns=0, intrinsics=INTR, depth_scale_m=0.001, objects=objects)
    frame = make_frame(meta, np.zeros((*shape, 3), np.uint8), np.zeros(shape, np.uint16), np.zeros(shape, np.uint8))
    poses = [failed_object_pose("mug", 0.6, [12.0, 12.0, 50.0, 52.0], "x"),   # the mug
             failed_object_pose("mug", 0.9, [11.0, 10.0, 49.0, 50.0], "x"),   # the mug, higher score: wins
             failed_object_pose("bowl", 0.8, [80.0, 20.0, 120.0, 70.0], "x"),  # on the can: wrong category
             failed_object_pose("can", 0.7, [100.0, 45.0, 140.0, 95.0], "x")]  # IoU < 0.5 with the can
    estimate = PoseEstimate(model_version="v", camera_id="c", frame_id="f", stamp_ns=0, objects=poses,
                            timing_ms=TimingMs(decode=0, model=0, total=0))
    record = DetectorRecord("detector")
    matched = matched_to_ground_truth(frame, estimate, record)
    assert [(o.score, o.instance_id) for o in matched.objects] == [(0.9, 1)]
    assert (record.false_positives, record.missed) == (3, 2)
