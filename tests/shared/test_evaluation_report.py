"""Report files: metrics.json, the markdown table, curve PNGs and overlays drawn where the geometry says."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from fsnet.shared.evaluation import PoseEvaluator
from fsnet.shared.evaluation.evaluate import add_frame, evaluate_frames
from fsnet.shared.evaluation.overlay import (
    GT_COLOUR,
    PRED_COLOUR,
    X_COLOUR,
    Y_COLOUR,
    Overlay,
    OverlayObject,
    _clip_near,
    draw_overlay,
)
from fsnet.shared.evaluation.report import write_report
from fsnet.shared.geometry import axis_angle_to_matrix
from fsnet.shared.messages import (
    FrameMeta,
    Intrinsics,
    ObjectAnnotation,
    PoseEstimate,
    TimingMs,
    failed_object_pose,
    make_frame,
    object_pose,
)

I3 = np.eye(3)
W, H = 320, 240
INTR = Intrinsics(fx=300.0, fy=300.0, cx=160.0, cy=120.0, width=W, height=H)
K = INTR.matrix()
CUBE = np.full(3, 0.1)
T_GT = np.array([-0.15, 0.0, 1.0])
T_PRED = np.array([0.15, 0.0, 1.0])


def small_summary() -> dict:
    ev = PoseEvaluator()
    for deg, cm in [(2.5, 1.2), (4.5, 4.2), (8.5, 1.7), (20.5, 0.7)]:
        R = axis_angle_to_matrix(np.array([np.radians(deg), 0, 0]))
        ev.add("camera", R, T_GT + [cm / 100, 0, 0], CUBE, I3, T_GT, CUBE)
    ev.add("can", I3, T_GT, CUBE, I3, T_GT, CUBE)
    ev.add_missing("can")
    return ev.summary()


def colour_near(pixel: np.ndarray, colour: tuple) -> bool:
    return bool(np.all(np.abs(pixel.astype(int) - np.array(colour[:3])) <= 40))


def known_overlay(symmetric: bool) -> Overlay:
    obj = OverlayObject(category="can" if symmetric else "camera", rotation_gt=I3, translation_gt_m=T_GT,
                        size_gt_m=CUBE, rotation_pred=I3, translation_pred_m=T_PRED, size_pred_m=CUBE,
                        symmetric=symmetric)
    return Overlay(name="sym" if symmetric else "asym", rgb=np.zeros((H, W, 3), np.uint8), K=K, objects=(obj,))


def test_write_report_writes_every_file_and_json_round_trips(tmp_path):
    summary = small_summary()
    paths = write_report(summary, tmp_path, overlays=[known_overlay(False)], title="Known set")
    assert [p.relative_to(tmp_path).as_posix() for p in paths] == [
        "metrics.json", "metrics.md", "accuracy_curves.png", "ap_curves.png", "overlays/asym.png"]
    assert json.loads((tmp_path / "metrics.json").read_text()) == json.loads(json.dumps(summary))
    md = (tmp_path / "metrics.md").read_text()
    assert md.startswith("# Known set")
    # camera: 5deg2cm 1/4, 5deg5cm 2/4, 10deg2cm 2/4, 10deg5cm 3/4, 10deg10cm 3/4; can: one of two perfect.
    camera_row = next(line for line in md.splitlines() if line.startswith("| camera | 4 |"))
    assert camera_row.endswith("| 25.0 | 50.0 | 50.0 | 75.0 | 75.0 |")
    can_row = next(line for line in md.splitlines() if line.startswith("| can | 2 |"))
    assert can_row == "| can | 2 | 50.0 | 50.0 | 50.0 | 50.0 | 50.0 | 50.0 | 50.0 | 50.0 |"
    assert any(line.startswith("| **mean** | 6 |") for line in md.splitlines())
    with Image.open(tmp_path / "accuracy_curves.png") as im:
        assert im.format == "PNG" and im.width > 1000
    assert not list(tmp_path.rglob(".*.tmp-*"))


def test_docs_list_every_summary_key():
    doc = (Path(__file__).resolve().parents[2] / "docs" / "evaluation.md").read_text()
    layout = doc[doc.index("`summary()` layout"):]
    summary = small_summary()
    block = summary["per_category"]["camera"]
    keys = {*summary, *block, *block["errors"], *block["accuracy"], *block["curves"], *summary["objects"][0],
            *summary["mean"]}
    assert sorted(k for k in keys if k not in layout) == []


def test_overlay_draws_boxes_and_fvr_vectors_where_they_project():
    img = np.asarray(draw_overlay(known_overlay(False)))
    assert img.shape == (H, W, 3)
    # Front top edge of the ground-truth box: y = -0.05, z = 0.95 -> v = 120 - 300 * 0.05 / 0.95 = 104.2,
    # between u = 96.8 and 128.4; of the prediction: between u = 191.6 and 223.2.
    assert colour_near(img[104, 112], GT_COLOUR)
    assert colour_near(img[104, 200], PRED_COLOUR)
    # Vectors from the predicted centre (205, 120): +Y (camera +y, down) 7.5 cm -> v = 142.5; +X -> u = 227.5.
    assert colour_near(img[131, 205], Y_COLOUR)
    assert colour_near(img[120, 216], X_COLOUR)


def test_symmetric_objects_get_no_red_vector():
    def red_pixels(overlay: Overlay) -> int:
        top = np.asarray(draw_overlay(overlay))[:150]  # above the legend, which has a red swatch
        return int(np.sum(np.all(np.abs(top.astype(int) - np.array(X_COLOUR[:3])) <= 40, axis=-1)))

    assert red_pixels(known_overlay(False)) > 20
    assert red_pixels(known_overlay(True)) == 0


def test_segments_behind_the_camera_are_clipped_to_the_near_plane():
    p, q = np.array([0.0, 0.0, -1.0]), np.array([0.0, 0.0, 1.0])
    clipped = _clip_near(p, q)
    assert clipped is not None and clipped[0][2] == pytest.approx(1e-3) and clipped[1][2] == 1.0
    assert _clip_near(-q, p) is None
    behind = Overlay(name="behind", rgb=np.zeros((H, W, 3), np.uint8), K=K, objects=(OverlayObject(
        category="laptop", rotation_gt=I3, translation_gt_m=np.array([0.0, 0.0, 0.02]), size_gt_m=np.full(3, 0.3)),))
    assert np.asarray(draw_overlay(behind)).any()


def test_overlay_names_must_be_plain_and_unique(tmp_path):
    summary = small_summary()
    with pytest.raises(ValueError, match="overlay name"):
        write_report(summary, tmp_path, overlays=[known_overlay(False), known_overlay(False)])
    bad = Overlay(name="../x", rgb=np.zeros((H, W, 3), np.uint8), K=K, objects=())
    with pytest.raises(ValueError, match="overlay name"):
        write_report(summary, tmp_path, overlays=[bad])
    assert list(tmp_path.iterdir()) == []


# --- evaluate_frames: pairing by instance id ----------------------------------------------------------------------

def gt(instance_id: int, t: np.ndarray, visible: bool = True) -> ObjectAnnotation:
    return ObjectAnnotation(instance_id=instance_id, category="camera", mesh_id="test/camera", rotation=I3.tolist(),
                            translation_m=list(t), size_m=list(CUBE), bbox_xyxy=[10, 10, 50, 50] if visible else None,
                            visible_fraction=1.0 if visible else 0.0, visible_pixels=100 if visible else 0)


def frame_with(seq: int, objects: list[ObjectAnnotation]):
    meta = FrameMeta(source_id="test", seq=seq, stamp_ns=0, intrinsics=INTR, objects=objects)
    return make_frame(meta, np.full((H, W, 3), 40, np.uint8), np.zeros((H, W), np.float32), np.zeros((H, W), np.uint8))


def estimate_with(poses) -> PoseEstimate:
    return PoseEstimate(model_version="test", camera_id="cam0", frame_id="f", stamp_ns=0, objects=poses,
                        timing_ms=TimingMs(decode=0, model=0, total=0))


def test_evaluate_frames_pairs_by_instance_and_counts_unanswered_visible_objects(tmp_path):
    box = [10.0, 10.0, 50.0, 50.0]
    f0 = frame_with(0, [gt(1, T_GT), gt(2, T_PRED, visible=False)])
    e0 = estimate_with([object_pose("camera", 0.9, box, I3, T_GT + [0.01, 0, 0], CUBE, instance_id=1)])
    f1 = frame_with(1, [gt(1, T_GT), gt(2, T_PRED), gt(3, T_PRED + [0, 0.2, 0])])
    e1 = estimate_with([failed_object_pose("camera", 0.9, box, "no points", instance_id=2),
                        object_pose("camera", 0.8, box, I3, T_PRED + [0, 0.2, 0], CUBE, instance_id=3)])
    summary, paths = evaluate_frames([(f0, e0), (f1, e1)], tmp_path, n_overlays=1, progress=False)
    cam = summary["per_category"]["camera"]
    # Frame 0: instance 1 scored, instance 2 never visible and not asked for; frame 1: 1 unanswered, 2 failed.
    assert cam["n_objects"] == 4 and cam["n_missing"] == 2
    assert [o["key"] for o in summary["objects"]] == ["test/0/1", "test/1/1", "test/1/2", "test/1/3"]
    assert summary["objects"][0]["trans_err_cm"] == pytest.approx(1.0, abs=1e-9)
    assert [p.name for p in paths][-1] == "test_000000.png"


def test_add_frame_refuses_poses_it_cannot_pair():
    box = [10.0, 10.0, 50.0, 50.0]
    f = frame_with(0, [gt(1, T_GT)])
    for poses, match in [([object_pose("camera", 0.9, box, I3, T_GT, CUBE)], "instance_id"),
                         ([object_pose("camera", 0.9, box, I3, T_GT, CUBE, instance_id=7)], "does not have"),
                         ([object_pose("camera", 0.9, box, I3, T_GT, CUBE, instance_id=1)] * 2, "two poses")]:
        with pytest.raises(ValueError, match=match):
            add_frame(PoseEvaluator(), f, estimate_with(poses))
