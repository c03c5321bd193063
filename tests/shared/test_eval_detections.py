"""``fsnet eval --detections``: NOCS Mask R-CNN result folders and BOP detection files, read and evaluated."""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import numpy as np
import pytest

from fsnet.shared.bop.frames import BopFrames
from fsnet.shared.bop.reader import ObjectMapping
from fsnet.shared.default_model import DEFAULT_MODEL_DIR
from fsnet.shared.detection.external import DetectionFileError, DetectionFiles
from fsnet.shared.evaluation.run import evaluate_checkpoint
from fsnet.shared.messages.images import mask_rle
from fsnet.shared.nocs.layout import CLASS_CATEGORIES
from tests.datasets import write_tiny_dataset

CLASS_IDS = {category: class_id for class_id, category in CLASS_CATEGORIES.items()}
H, W = 6, 8


def write_pickle(path: Path, obj: object) -> Path:
    path.write_bytes(pickle.dumps(obj, protocol=2))
    return path


def mask_of(y1: int, x1: int, y2: int, x2: int) -> np.ndarray:
    m = np.zeros((H, W), bool)
    m[y1:y2, x1:x2] = True
    return m


def nocs_result(detections: list[tuple[str, float, tuple[int, int, int, int]]]) -> dict:
    """A Mask R-CNN result dict of boxes (y1, x1, y2, x2) with box-shaped masks."""
    return {"pred_class_ids": np.array([CLASS_IDS[c] for c, _, _ in detections], np.int32),
            "pred_scores": np.array([s for _, s, _ in detections], np.float32),
            "pred_bboxes": np.array([b for _, _, b in detections], np.int32).reshape(-1, 4),
            "pred_masks": np.stack([mask_of(*b) for _, _, b in detections], axis=-1) if detections
            else np.zeros((H, W, 0), bool)}


# --- the NOCS folder ---------------------------------------------------------------------------------------------

def test_a_nocs_results_folder_reads_boxes_as_xyxy_with_masks(tmp_path):
    write_pickle(tmp_path / "results_test_scene_1_0003.pkl", nocs_result([("mug", 0.9, (1, 2, 4, 6))]))
    write_pickle(tmp_path / "results_val_00042_0000.pkl", nocs_result([]))
    (tmp_path / "notes.txt").write_text("not a result")
    files = DetectionFiles(tmp_path)
    assert files.n_images == 2
    (mug,) = files.image(1, 3, H, W)
    assert (mug.category, mug.bbox_xyxy) == ("mug", (2.0, 1.0, 6.0, 4.0))
    assert mug.score == pytest.approx(0.9) and mug.mask.sum() == 12 and mug.mask[1:4, 2:6].all()
    assert files.image(42, 0, H, W) == []
    assert files.image(7, 7, H, W) == [] and files.counts.images_without_entry == 1


def test_a_result_pickle_that_names_a_function_is_refused_unrun(tmp_path):
    class Exploit:
        def __reduce__(self):
            return (print, ("pwned",))

    write_pickle(tmp_path / "results_test_scene_1_0000.pkl", {"pred_class_ids": Exploit()})
    with pytest.raises(DetectionFileError, match="print is not allowed"):
        DetectionFiles(tmp_path).image(1, 0, H, W)


def test_a_result_pickle_that_allocates_bytes_is_refused(tmp_path):
    class Allocate:
        def __reduce__(self):
            return (bytes, (10 ** 12,))

    write_pickle(tmp_path / "results_test_scene_1_0000.pkl", {"pred_class_ids": Allocate()})
    with pytest.raises(DetectionFileError, match="bytes with arguments is not allowed"):
        DetectionFiles(tmp_path).image(1, 0, H, W)


@pytest.mark.parametrize("change, message", [
    ({"pred_masks": np.zeros((3, 3, 1), bool)}, "pred_masks has shape"),
    ({"pred_class_ids": np.array([9])}, "not a NOCS class id"),
    ({"pred_scores": np.array([0.5, 0.4])}, "pred_scores must be"),
])
def test_a_malformed_result_names_its_file_and_field(tmp_path, change, message):
    path = write_pickle(tmp_path / "results_test_scene_1_0000.pkl", nocs_result([("can", 0.5, (0, 0, 2, 2))]) | change)
    with pytest.raises(DetectionFileError, match=message) as error:
        DetectionFiles(tmp_path).image(1, 0, H, W)
    assert str(path) in str(error.value)


def test_a_folder_without_results_or_with_two_splits_is_refused(tmp_path):
    with pytest.raises(DetectionFileError, match="holds no NOCS Mask R-CNN result"):
        DetectionFiles(tmp_path)
    for split in ("test", "val"):
        write_pickle(tmp_path / f"results_{split}_scene_1_0000.pkl", nocs_result([]))
    with pytest.raises(DetectionFileError, match="both scene 1 image 0"):
        DetectionFiles(tmp_path)
    with pytest.raises(DetectionFileError, match="does not exist"):
        DetectionFiles(tmp_path / "nowhere")


# --- the BOP file ------------------------------------------------------------------------------------------------

def bop_record(scene: int, image: int, obj_id: int, score: float, xywh: list[float], mask=None) -> dict:
    record = {"scene_id": scene, "image_id": image, "category_id": obj_id, "score": score, "bbox": xywh, "time": 0.1}
    if mask is not None:
        record["segmentation"] = mask_rle(mask).rle.model_dump()
    return record


MAP = {3: ObjectMapping("bowl", np.eye(3)), 5: ObjectMapping("mug", np.eye(3))}


def test_a_bop_file_maps_obj_ids_and_counts_unmapped_ones(tmp_path):
    path = tmp_path / "dets.json"
    path.write_text(json.dumps([bop_record(2, 10, 5, 0.8, [2, 1, 4, 3], mask_of(1, 2, 4, 6)),
                                bop_record(2, 10, 3, 0.6, [0, 0, 1.5, 2.5]), bop_record(2, 10, 17, 0.9, [0, 0, 1, 1]),
                                bop_record(2, 11, 3, 0.5, [0, 0, 1, 1])]))
    files = DetectionFiles(path, MAP)
    mug, bowl = files.image(2, 10, H, W)
    assert (mug.category, mug.bbox_xyxy, bowl.category, bowl.bbox_xyxy) == (
        "mug", (2.0, 1.0, 6.0, 4.0), "bowl", (0.0, 0.0, 1.5, 2.5))
    assert mug.mask.sum() == 12 and bowl.mask is None
    assert files.counts.unmapped == {17: 1}
    assert files.n_images == 2


@pytest.mark.parametrize("record, message", [
    ({"scene_id": 1, "image_id": "0", "category_id": 3, "score": 1, "bbox": [0, 0, 1, 1]}, "image_id must be"),
    ({"scene_id": 1, "image_id": 0, "category_id": 3, "score": "high", "bbox": [0, 0, 1, 1]}, "score must be"),
    ({"scene_id": 1, "image_id": 0, "category_id": 3, "score": 1, "bbox": [0, 0, -1, 1]}, "negative size"),
    ({"scene_id": 1, "image_id": 0, "category_id": 3, "score": 1, "bbox": [0, 0, 1, 1],
      "segmentation": {"size": [3, 3], "counts": "09"}}, "is not the image's"),
    ({"scene_id": 1, "image_id": 0, "category_id": 3, "score": 1, "bbox": [0, 0, 1, 1],
      "segmentation": {"size": [H, W], "counts": "0:"}}, "not a valid COCO RLE"),
    ({"scene_id": 1, "image_id": 0, "category": "dog", "score": 1, "bbox": [0, 0, 1, 1]}, "category 'dog'"),
])
def test_a_malformed_bop_record_is_named(tmp_path, record, message):
    path = tmp_path / "dets.json"
    path.write_text(json.dumps([bop_record(1, 0, 3, 0.5, [0, 0, 1, 1]), record]))
    with pytest.raises(DetectionFileError, match=message) as error:
        DetectionFiles(path, MAP).image(1, 0, H, W)
    assert "record 1" in str(error.value)


def test_obj_ids_without_a_category_map_are_refused_and_a_non_list_too(tmp_path):
    path = tmp_path / "dets.json"
    path.write_text(json.dumps([bop_record(1, 0, 3, 0.5, [0, 0, 1, 1])]))
    with pytest.raises(DetectionFileError, match="--category-map"):
        DetectionFiles(path).image(1, 0, H, W)
    path.write_text(json.dumps({"scene_id": 1}))
    with pytest.raises(DetectionFileError, match="not a list"):
        DetectionFiles(path)


# --- fsnet eval with detections ------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return write_tiny_dataset(tmp_path_factory.mktemp("tiny"), "test", scenes=3, views=2, seed=11) / "test"


def ground_truth_detections(frames: BopFrames) -> list[tuple[tuple[int, int], list]]:
    """Per image: (scene, image) and each visible object's (category, score, bbox_xyxy, mask)."""
    out = []
    for index in range(len(frames)):
        frame = frames[index]
        found = [(o.category, 1.0 - 0.1 * k, o.bbox_xyxy, frame.mask == o.instance_id)
                 for k, o in enumerate(o for o in frame.meta.objects if o.bbox_xyxy is not None)]
        out.append((frames.image_key(index)[1:], found))
    return out


def test_eval_on_nocs_results_and_on_the_same_bop_file_gives_the_same_report(tiny, tmp_path):
    frames = BopFrames([tiny])
    per_image = ground_truth_detections(frames)
    folder = tmp_path / "mrcnn"
    folder.mkdir()
    records = []
    for (scene, image), found in per_image:
        write_pickle(folder / f"results_test_scene_{scene}_{image:04d}.pkl", {
            "pred_class_ids": np.array([CLASS_IDS[c] for c, _, _, _ in found]),
            "pred_scores": np.array([s for _, s, _, _ in found]),
            "pred_bboxes": np.array([[b[1], b[0], b[3], b[2]] for _, _, b, _ in found]).reshape(-1, 4),
            "pred_masks": np.stack([m for _, _, _, m in found], axis=-1)})
        records += [{"scene_id": scene, "image_id": image, "category": c, "score": s,
                     "bbox": [b[0], b[1], b[2] - b[0], b[3] - b[1]], "segmentation": mask_rle(m).rle.model_dump()}
                    for c, s, b, m in found]
    (tmp_path / "dets.json").write_text(json.dumps(records))
    reports = {}
    for name, source in (("nocs", folder), ("bop", tmp_path / "dets.json")):
        summary, files = evaluate_checkpoint(DEFAULT_MODEL_DIR, tiny, tmp_path / name, boxes="detections",
                                             detections=source, progress=False, n_overlays=0)
        reports[name] = summary
        assert (tmp_path / name / "metrics.md") in files
    nocs, bop = reports["nocs"], reports["bop"]
    visible = sum(len(found) for _, found in per_image)
    assert nocs["n_objects"] == visible and nocs["mean"]["n_missing"] == 0
    assert nocs["detection"]["mean_ap50"] == pytest.approx(100.0) and nocs["detection"]["false_positives"] == 0
    assert nocs["detection"]["images_without_entry"] == 0
    assert nocs["nocs_protocol"]["mean"]["n_predictions"] == visible
    assert nocs["nocs_protocol"]["mean"]["ap"] == bop["nocs_protocol"]["mean"]["ap"]
    assert nocs["mean"]["accuracy"] == bop["mean"]["accuracy"]
    text = (tmp_path / "nocs" / "metrics.md").read_text()
    assert "## NOCS protocol: mAP (%)" in text and "comparable, legacy IoU (published tables)" in text


def test_boxes_from_a_file_pose_as_ground_truth_boxes_do(tiny, tmp_path):
    frames = BopFrames([tiny])
    records = [{"scene_id": s, "image_id": i, "category": c, "score": 1.0,
                "bbox": [b[0], b[1], b[2] - b[0], b[3] - b[1]]}
               for (s, i), found in ground_truth_detections(frames) for c, _, b, _ in found]
    (tmp_path / "boxes.json").write_text(json.dumps(records))
    by_boxes, _ = evaluate_checkpoint(DEFAULT_MODEL_DIR, tiny, tmp_path / "boxes", detections=tmp_path / "boxes.json",
                                      boxes="detections", progress=False, n_overlays=0)
    by_gt, _ = evaluate_checkpoint(DEFAULT_MODEL_DIR, tiny, tmp_path / "gt", progress=False, n_overlays=0)
    errors = [(o["rot_err_deg"], o["trans_err_cm"]) for o in by_boxes["objects"]]
    assert sorted(errors) == sorted((o["rot_err_deg"], o["trans_err_cm"]) for o in by_gt["objects"])
    # The protocol sees the same predictions either way: objects without a box are no detections.
    assert by_gt["nocs_protocol"]["mean"]["n_predictions"] == by_boxes["nocs_protocol"]["mean"]["n_predictions"]
    assert by_gt["nocs_protocol"]["mean"]["ap"] == by_boxes["nocs_protocol"]["mean"]["ap"]


def test_eval_refuses_detections_with_several_splits_and_without_the_flag(tiny, tmp_path):
    with pytest.raises(ValueError, match="go together"):
        evaluate_checkpoint(DEFAULT_MODEL_DIR, tiny, tmp_path / "x", boxes="detections", progress=False)
    both = tmp_path / "two"
    write_tiny_dataset(both, "a", scenes=1, views=1, seed=1)
    write_tiny_dataset(both, "b", scenes=1, views=1, seed=2)
    (tmp_path / "d.json").write_text("[]")
    with pytest.raises(ValueError, match="must be one split"):
        evaluate_checkpoint(DEFAULT_MODEL_DIR, both, tmp_path / "y", boxes="detections",
                            detections=tmp_path / "d.json", progress=False)
