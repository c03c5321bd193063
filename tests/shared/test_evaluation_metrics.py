"""Per-object errors and their aggregation: hand-made cases with known answers."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fsnet.shared.evaluation import PoseEvaluator, object_errors, object_symmetric
from fsnet.shared.evaluation.curves import average_precision
from fsnet.shared.evaluation.symmetric_iou import y_rotation
from fsnet.shared.geometry import axis_angle_to_matrix, random_rotations
from fsnet.shared.messages import ObjectAnnotation, failed_object_pose, object_pose

I3 = np.eye(3)
T0 = np.array([0.05, -0.02, 0.8])
CAN = np.array([0.068, 0.146, 0.072])
CAMERA = np.array([0.088, 0.128, 0.156])


def rot_x_deg(deg: float) -> np.ndarray:
    return axis_angle_to_matrix(np.array([np.radians(deg), 0.0, 0.0]))


# --- per-object errors --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("category", ["camera", "can", "mug"])
def test_identity_has_zero_errors_and_iou_one(category):
    R = random_rotations(1, np.random.default_rng(0))[0]
    e = object_errors(category, R, T0, CAMERA, R, T0, CAMERA)
    assert (e.rot_err_deg, e.trans_err_cm, e.size_err_cm, e.size_rel_err) == pytest.approx((0, 0, 0, 0), abs=1e-5)
    assert e.iou_3d == pytest.approx(1.0, abs=1e-9)
    assert e.iou_3d_legacy == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize("category", ["camera", "can"])
def test_30_degrees_about_x_is_30_degrees_for_every_object(category):
    # A tilt about X moves the Y axis by the same angle, so the symmetric error sees it too.
    e = object_errors(category, rot_x_deg(30.0), T0, CAN, I3, T0, CAN)
    assert e.rot_err_deg == pytest.approx(30.0, abs=1e-9)
    assert e.iou_3d < 0.9


def test_spin_about_y_costs_nothing_for_a_symmetric_object_only():
    spun = y_rotation(np.radians(30.0))
    can = object_errors("can", spun, T0, CAN, I3, T0, CAN)
    camera = object_errors("camera", spun, T0, CAMERA, I3, T0, CAMERA)
    assert can.symmetric and not camera.symmetric
    assert can.rot_err_deg == pytest.approx(0.0, abs=1e-9)
    assert can.iou_3d == pytest.approx(1.0, abs=1e-6)
    assert camera.rot_err_deg == pytest.approx(30.0, abs=1e-9)
    assert camera.iou_3d < 0.9


@pytest.mark.parametrize("handle_visible, symmetric, rot_err_deg", [(True, False, 30.0), (None, False, 30.0),
                                                                    (False, True, 0.0)])
def test_mug_is_symmetric_only_when_its_handle_is_hidden(handle_visible, symmetric, rot_err_deg):
    assert object_symmetric("mug", handle_visible) is symmetric
    e = object_errors("mug", y_rotation(np.radians(30.0)), T0, CAN, I3, T0, CAN, handle_visible=handle_visible)
    assert e.symmetric is symmetric
    assert e.rot_err_deg == pytest.approx(rot_err_deg, abs=1e-9)


def test_known_shift_and_size_errors():
    size_pred = CAMERA + [0.01, -0.02, 0.03]
    e = object_errors("camera", I3, T0 + [0.03, 0.04, 0.0], size_pred, I3, T0, CAMERA)
    assert e.trans_err_cm == pytest.approx(5.0, abs=1e-12)
    assert e.size_err_cm == pytest.approx(2.0, abs=1e-12)
    assert e.size_rel_err == pytest.approx(np.mean([0.01 / 0.088, 0.02 / 0.128, 0.03 / 0.156]), abs=1e-12)
    assert e.rot_err_deg == pytest.approx(0.0, abs=1e-9)


def test_cube_shifted_by_a_third_of_its_side_has_iou_one_half():
    cube = np.full(3, 0.09)
    assert object_errors("laptop", I3, T0 + [0.03, 0, 0], cube, I3, T0, cube).iou_3d == pytest.approx(0.5, abs=1e-12)


def test_bad_inputs_are_refused():
    with pytest.raises(ValueError, match="rotation_pred"):
        object_errors("can", 2 * I3, T0, CAN, I3, T0, CAN)
    with pytest.raises(ValueError, match="size_gt_m"):
        object_errors("can", I3, T0, CAN, I3, T0, [0.1, 0.0, 0.1])
    with pytest.raises(ValueError, match="translation_pred_m"):
        object_errors("can", I3, [0.0, np.nan, 1.0], CAN, I3, T0, CAN)
    with pytest.raises(ValueError, match="size_pred_m"):
        object_errors("can", I3, T0, [0.1, -0.01, 0.1], I3, T0, CAN)
    with pytest.raises(ValueError, match="unknown category"):
        object_errors("teapot", I3, T0, CAN, I3, T0, CAN)


# --- aggregation --------------------------------------------------------------------------------------------------

def annotation(category: str, R: np.ndarray, t: np.ndarray, size: np.ndarray, **kw) -> ObjectAnnotation:
    return ObjectAnnotation(instance_id=kw.pop("instance_id", 1), category=category, mesh_id=f"test/{category}",
                            rotation=R.tolist(), translation_m=list(t), size_m=list(size),
                            bbox_xyxy=[0, 0, 10, 10], visible_fraction=1.0, visible_pixels=100, **kw)


# camera: (rotation error about X in degrees, shift along x in cm). 5deg2cm passes 1, 5deg5cm 2,
# 10deg2cm 2, 10deg5cm 3, 10deg10cm 3 of 4.
CAMERA_CASES = [(2.5, 1.2), (4.5, 4.2), (8.5, 1.7), (20.5, 0.7)]
# laptop: cubes shifted along x so that the IoU is 0.805, 0.605, 0.405, 0.205 (off the 0.01 grid of the
# curve, so that no value sits on a threshold): d = s (1 - iou) / (1 + iou).
LAPTOP_IOUS = [0.805, 0.605, 0.405, 0.205]
CUBE_M = 0.2


def known_evaluator() -> PoseEvaluator:
    ev = PoseEvaluator()
    for deg, cm in CAMERA_CASES:
        ev.add("camera", rot_x_deg(deg), T0 + [cm / 100, 0, 0], CAMERA, I3, T0, CAMERA)
    cube = np.full(3, CUBE_M)
    for iou in LAPTOP_IOUS:
        d = CUBE_M * (1 - iou) / (1 + iou)
        ev.add("laptop", I3, T0 + [d, 0, 0], cube, I3, T0, cube)
    return ev


def test_accuracy_at_the_operating_points_has_the_known_counts():
    s = known_evaluator().summary()
    cam, lap = s["per_category"]["camera"]["accuracy"], s["per_category"]["laptop"]["accuracy"]
    assert [cam[k] for k in ("5deg2cm", "5deg5cm", "10deg2cm", "10deg5cm", "10deg10cm")] == [0.25, 0.5, 0.5, 0.75, 0.75]
    assert [lap[k] for k in ("iou25", "iou50", "iou75")] == [0.75, 0.5, 0.25]
    # Laptop shifts are 2.16, 4.92, 8.47, 13.2 cm with no rotation.
    assert [lap[k] for k in ("5deg2cm", "5deg5cm", "10deg10cm")] == [0.0, 0.5, 0.75]
    # The mean is over categories, unweighted.
    assert s["mean"]["accuracy"]["iou50"] == pytest.approx((cam["iou50"] + 0.5) / 2)
    assert s["mean"]["n_objects"] == 8 and s["mean"]["n_categories"] == 2
    assert s["categories"] == ["camera", "laptop"]


def test_mean_errors_and_curves_have_the_known_values():
    s = known_evaluator().summary()
    cam = s["per_category"]["camera"]
    assert cam["errors"]["rot_err_deg_mean"] == pytest.approx(np.mean([c[0] for c in CAMERA_CASES]), abs=1e-9)
    assert cam["errors"]["trans_err_cm_median"] == pytest.approx(np.median([c[1] for c in CAMERA_CASES]), abs=1e-9)
    rot_deg = np.array(s["thresholds"]["rot_deg"])
    rot_curve = np.array(cam["curves"]["rot_deg"]["accuracy"])
    expected = np.array([np.mean([deg <= thr for deg, _ in CAMERA_CASES]) for thr in rot_deg])
    np.testing.assert_array_equal(rot_curve, expected)
    iou = np.array(s["thresholds"]["iou"])
    iou_curve = np.array(s["per_category"]["laptop"]["curves"]["iou"]["accuracy"])
    np.testing.assert_allclose(iou_curve, [np.mean([v > tau for v in LAPTOP_IOUS]) for tau in iou], atol=0)


def test_missing_predictions_fail_every_threshold_but_leave_mean_errors_alone():
    ev = known_evaluator()
    ev.add_missing("camera")
    s = ev.summary()
    cam = s["per_category"]["camera"]
    assert cam["n_objects"] == 5 and cam["n_missing"] == 1
    assert cam["accuracy"]["10deg5cm"] == pytest.approx(3 / 5)
    assert cam["errors"]["rot_err_deg_mean"] == pytest.approx(np.mean([c[0] for c in CAMERA_CASES]), abs=1e-9)
    assert cam["curves"]["iou"]["accuracy"][0] == pytest.approx(4 / 5)


def test_summary_is_json_and_independent_of_insertion_order():
    ev = known_evaluator()
    shuffled = PoseEvaluator()
    shuffled.records = [ev.records[i] for i in np.random.default_rng(0).permutation(len(ev.records))]
    a, b = ev.summary(), shuffled.summary()
    json.dumps(a, allow_nan=False)
    assert a["per_category"] == b["per_category"] and a["mean"] == b["mean"]


def test_add_estimate_pairs_messages_and_counts_failures_as_missing():
    R = rot_x_deg(4.0)
    ev = PoseEvaluator()
    gt = annotation("mug", I3, T0, CAN, handle_visible=False)
    got = ev.add_estimate(object_pose("mug", 0.9, [0, 0, 10, 10], R, T0, CAN), gt, key="f0/1")
    assert got.symmetric and got.rot_err_deg == pytest.approx(4.0, abs=1e-9) and got.key == "f0/1"
    assert ev.add_estimate(failed_object_pose("mug", 0.9, [0, 0, 10, 10], "too few points"), gt).missing
    assert ev.add_estimate(None, gt).missing
    with pytest.raises(ValueError, match="paired"):
        ev.add_estimate(object_pose("can", 0.9, [0, 0, 10, 10], R, T0, CAN), gt)


# --- average precision --------------------------------------------------------------------------------------------

def test_average_precision_of_a_hand_ranked_list():
    # Ranked TP, FP, TP of 3 objects: precision envelope 1, 2/3 at recall 1/3, 2/3; AP = 1/3 + 2/9.
    assert average_precision([0.9, 0.8, 0.7], [True, False, True], 3) == pytest.approx(5 / 9, abs=1e-12)


def test_tied_scores_form_one_block():
    # All tied: one operating point, precision 2/3 at recall 2/3, whatever the order.
    for order in ([True, True, False], [False, True, True]):
        assert average_precision([1.0, 1.0, 1.0], order, 3) == pytest.approx(4 / 9, abs=1e-12)


def test_average_precision_matches_a_naive_sum_over_true_positives():
    # With distinct scores, VOC AP = (1 / n_gt) * sum over true positives of the best precision at or after them.
    rng = np.random.default_rng(4)
    for _ in range(20):
        n = int(rng.integers(1, 30))
        scores, tp = rng.permutation(n).astype(float), rng.random(n) < 0.6
        n_gt = n + int(rng.integers(0, 5))
        ranked = tp[np.argsort(-scores)]
        precision = np.cumsum(ranked) / np.arange(1, n + 1)
        naive = sum(precision[i:].max() for i in range(n) if ranked[i]) / n_gt
        assert average_precision(scores, tp, n_gt) == pytest.approx(naive, abs=1e-12)
