"""Training samples: box jitter, point-wise relabelling vs mask labels, train = inference path, collate."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
import torch

from fsnet.shared.categories import CATEGORIES
from fsnet.shared.data import (
    BATCH_KEYS,
    BoxJitterConfig,
    ObjectSample,
    SampleConfig,
    SkipReason,
    box_labels,
    collate,
    crop_object,
    jitter_bbox,
    mask_labels,
    object_sample,
    samples_from_frame,
)
from fsnet.shared.data.synthetic import table_scene
from fsnet.shared.messages import Intrinsics
from fsnet.shared.messages.frame import make_frame

# Half the REAL275 camera: the same field of view at a quarter of the pixels (faster tests).
CAMERA = Intrinsics(fx=295.5, fy=295.08, cx=161.26, cy=122.06, width=320, height=240)
CONFIG = SampleConfig()
BOX_LABELS = SampleConfig(point_labels="box")
MASK_LABELS = SampleConfig(point_labels="mask")


@pytest.fixture(scope="module")
def frames():
    return [table_scene(CAMERA, np.random.default_rng(seed), n_objects=4, depth_noise_m=0.001, seq=seed)
            for seed in range(4)]


def test_jitter_shifts_and_scales_within_the_configured_ranges():
    rng = np.random.default_rng(0)
    config = BoxJitterConfig(shift_fraction=0.1, scale_range=(0.9, 1.2))
    box = (100.0, 50.0, 180.0, 90.0)  # 80 x 40 px, centre (140, 70)
    jittered = np.array([jitter_bbox(box, config, rng) for _ in range(2000)])
    width, height = jittered[:, 2] - jittered[:, 0], jittered[:, 3] - jittered[:, 1]
    centre_u, centre_v = jittered[:, [0, 2]].mean(1), jittered[:, [1, 3]].mean(1)
    assert width.min() >= 0.9 * 80 and width.max() <= 1.2 * 80
    assert height.min() >= 0.9 * 40 and height.max() <= 1.2 * 40
    assert np.abs(centre_u - 140).max() <= 8 and np.abs(centre_v - 70).max() <= 4
    # The draws fill their ranges (2000 uniform draws leave no gap over 2 % of a range).
    assert width.max() - width.min() > 0.98 * 0.3 * 80 and np.abs(centre_u - 140).max() > 0.98 * 8
    identity = BoxJitterConfig(shift_fraction=0.0, scale_range=(1.0, 1.0))
    assert jitter_bbox(box, identity, rng) == pytest.approx(box)
    with pytest.raises(ValueError, match="scale_range"):
        BoxJitterConfig(scale_range=(1.2, 0.9))


def test_relabelling_agrees_with_the_mask_and_errs_only_within_the_margin(frames):
    rng = np.random.default_rng(0)
    agree = total = missed = 0
    for frame in frames:
        for sample in samples_from_frame(frame, BOX_LABELS, rng):
            by_mask = mask_labels(frame.mask, sample.pixels_vu, sample.instance_id)
            agree += int((by_mask == sample.seg).sum())
            total += len(by_mask)
            # Mask says object, geometry says background: only depth noise beyond the margin can do that.
            missed += int(((by_mask == 1) & (sample.seg == 0)).sum())
            # Geometry says object, mask says background: support plane or a neighbour, and then it
            # must be within the margin of the box surface (nothing visible lies deep inside a box).
            extra = (by_mask == 0) & (sample.seg == 1)
            points_obj = (sample.points_cam_m[extra] - sample.translation_m) @ sample.rotation
            depth_inside = np.min(0.5 * sample.size_m - np.abs(points_obj), axis=1)
            assert np.all(depth_inside <= 0.005)  # 5 sigma of the 1 mm depth noise
    assert agree / total > 0.95  # 0.977 measured; the misses are the table ring inside the margin
    assert missed / total < 1e-3


def test_relabelling_marks_the_background_a_jittered_box_adds(frames):
    frame = frames[0]
    annotation = frame.meta.objects[0]
    grown = SampleConfig(point_labels="box", jitter=BoxJitterConfig(shift_fraction=0.0, scale_range=(1.5, 1.5)))
    sample = object_sample(frame, annotation, grown, np.random.default_rng(0))
    by_mask = mask_labels(frame.mask, sample.pixels_vu, annotation.instance_id)
    assert (by_mask == 0).sum() > 0.2 * len(by_mask)  # the larger box adds plenty of background
    assert ((by_mask == 0) & (sample.seg == 0)).sum() > 0.9 * (by_mask == 0).sum()


def test_mask_labels_are_the_instance_mask_and_box_labels_the_default(frames):
    assert CONFIG.point_labels == "box"
    n_samples = differ = 0
    for frame in frames:
        by_mask = samples_from_frame(frame, MASK_LABELS, np.random.default_rng(1))
        by_box = samples_from_frame(frame, CONFIG, np.random.default_rng(1))
        for mask_sample, box_sample in zip(by_mask, by_box, strict=True):
            truth = mask_labels(frame.mask, mask_sample.pixels_vu, mask_sample.instance_id)
            np.testing.assert_array_equal(mask_sample.seg, truth)
            differ += int((box_sample.seg != truth).sum())  # same draws, so the same points
            n_samples += 1
    assert n_samples >= 8 and differ > 0  # the label sources differ on these frames


def test_box_labels_match_an_explicit_point_in_box_check():
    rng = np.random.default_rng(3)
    rotation = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    rotation *= np.linalg.det(rotation)
    translation, size = np.array([0.1, -0.05, 0.8]), np.array([0.1, 0.2, 0.3])
    points_obj = rng.uniform(-0.2, 0.2, size=(5000, 3))
    labels = box_labels(points_obj @ rotation.T + translation, rotation, translation, size, margin_m=0.01)
    expected = (np.abs(points_obj) <= size / 2 + 0.01).all(axis=1)
    np.testing.assert_array_equal(labels, expected.astype(np.int64))
    with pytest.raises(ValueError, match="margin_m"):
        box_labels(points_obj, rotation, translation, size, margin_m=-1.0)


def test_training_samples_are_made_by_the_inference_crop(frames):
    frame = frames[1]
    for annotation in frame.meta.objects:
        sample = object_sample(frame, annotation, CONFIG, np.random.default_rng(11))
        if isinstance(sample, SkipReason):
            continue
        # The inference path on the same box with the generator in the same state.
        rng = np.random.default_rng(11)
        box = jitter_bbox(tuple(annotation.bbox_xyxy), CONFIG.jitter, rng)
        assert box == sample.bbox_xyxy
        crop = crop_object(frame.depth_m, CAMERA.matrix(), box, annotation.category, CONFIG.crop, rng)
        np.testing.assert_array_equal(sample.points_cam_m, crop.points_cam_m)
        np.testing.assert_array_equal(sample.pixels_vu, crop.pixels_vu)
        assert sample.n_valid == crop.n_valid


def test_samples_carry_the_annotation_labels_and_are_deterministic(frames):
    frame = frames[2]
    a = samples_from_frame(frame, CONFIG, np.random.default_rng(5))
    b = samples_from_frame(frame, CONFIG, np.random.default_rng(5))
    assert len(a) == len(b) > 0
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.points_cam_m, y.points_cam_m)
        np.testing.assert_array_equal(x.seg, y.seg)
    by_id = {o.instance_id: o for o in frame.meta.objects}
    for sample in a:
        annotation = by_id[sample.instance_id]
        np.testing.assert_array_equal(sample.rotation, annotation.rotation_matrix())
        np.testing.assert_array_equal(sample.size_m, annotation.size_m)
        assert sample.points_cam_m.shape == (CONFIG.crop.n_points, 3)
        assert sample.seg.sum() >= CONFIG.min_labelled_object_points


def test_skips_are_counted_by_reason(frames):
    frame = frames[0]
    objects = list(frame.meta.objects)
    objects[0] = objects[0].model_copy(update={"bbox_xyxy": None})
    objects[1] = objects[1].model_copy(update={"visible_pixels": 3})
    # A box over bare table: a crop, but none of its points is on the object.
    objects[2] = objects[2].model_copy(update={"bbox_xyxy": [0.0, 230.0, 40.0, 240.0]})
    meta = frame.meta.model_copy(update={"objects": objects})
    edited = make_frame(meta, frame.rgb, frame.depth, frame.mask)
    skips: Counter[str] = Counter()
    samples = samples_from_frame(edited, SampleConfig(jitter=BoxJitterConfig(0.0, (1.0, 1.0))),
                                 np.random.default_rng(0), skips)
    assert skips == {SkipReason.NO_BOX: 1, SkipReason.FEW_VISIBLE_PIXELS: 1, SkipReason.FEW_OBJECT_POINTS: 1}
    assert [s.instance_id for s in samples] == [objects[3].instance_id]


def test_uint16_depth_gives_the_same_crop_up_to_quantisation(frames):
    frame = frames[3]
    scale = 0.0001
    depth_u16 = np.round(frame.depth_m / scale).astype(np.uint16)
    meta = frame.meta.model_copy(update={"depth_scale_m": scale})
    quantised = make_frame(meta, frame.rgb, depth_u16, frame.mask)
    annotation = frame.meta.objects[0]
    a = object_sample(frame, annotation, CONFIG, np.random.default_rng(2))
    b = object_sample(quantised, annotation, CONFIG, np.random.default_rng(2))
    np.testing.assert_array_equal(a.pixels_vu, b.pixels_vu)
    np.testing.assert_allclose(a.points_cam_m, b.points_cam_m, atol=scale)


def test_collate_gives_the_agreed_keys_shapes_and_dtypes(frames):
    samples = [s for f in frames for s in samples_from_frame(f, CONFIG, np.random.default_rng(0))]
    batch = collate(samples)
    n, b = CONFIG.crop.n_points, len(samples)
    assert tuple(batch) == BATCH_KEYS
    expected = {"points": ((b, n, 3), torch.float32), "category": ((b,), torch.int64),
                "seg": ((b, n), torch.int64), "rotation": ((b, 3, 3), torch.float32),
                "translation_m": ((b, 3), torch.float32), "size_m": ((b, 3), torch.float32),
                "symmetric": ((b,), torch.bool), "instance_id": ((b,), torch.int64),
                "visible_fraction": ((b,), torch.float32), "n_valid": ((b,), torch.int64)}
    for key, (shape, dtype) in expected.items():
        assert tuple(batch[key].shape) == shape and batch[key].dtype == dtype, key
    for i, sample in enumerate(samples):
        assert CATEGORIES[int(batch["category"][i])] == sample.category
        # Analytic mugs show their handle: only bottle, bowl and can are symmetric.
        assert bool(batch["symmetric"][i]) == (sample.category in ("bottle", "bowl", "can"))
        np.testing.assert_array_equal(batch["points"][i].numpy(), sample.points_cam_m)
    with pytest.raises(ValueError, match="at least one"):
        collate([])
    short = ObjectSample(**{**samples[0].__dict__, "points_cam_m": samples[0].points_cam_m[:5]})
    with pytest.raises(ValueError, match="same point count"):
        collate([samples[0], short])
