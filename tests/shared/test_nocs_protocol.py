"""The NOCS evaluation protocol: hand-made cases with known answers, the fast matching against literal loops,
and the per-pair errors against a transcription of the published code's arithmetic."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fsnet.shared.evaluation.box_iou import box_iou_3d
from fsnet.shared.evaluation.errors import translation_error_cm
from fsnet.shared.evaluation.legacy_iou import nocs_legacy_iou
from fsnet.shared.evaluation.nocs_protocol import (
    CM_THRESHOLDS,
    DEG_THRESHOLDS,
    IOU_THRESHOLDS,
    GroundTruthObject,
    NocsProtocol,
    PredictedObject,
    average_precision,
    iou_matches,
    pose_matches,
)
from fsnet.shared.evaluation.symmetric_iou import y_rotation
from fsnet.shared.geometry import axis_angle_to_matrix, random_rotations
from fsnet.shared.geometry.rotations import rotation_error_deg

I3 = np.eye(3)
CAMERA = np.array([0.12, 0.08, 0.06])


# --- step 3: average precision ----------------------------------------------------------------------------------

def test_ap_of_a_hand_ranked_list():
    # Ranked T, F, T of 3 objects: precision 1, 1/2, 2/3 at recall 1/3, 1/3, 2/3 -> 1/3 * 1 + 1/3 * 2/3 = 5/9.
    ap = average_precision(np.array([True, False, True]), np.array([0.9, 0.8, 0.7]), n_gt=3)
    assert ap == pytest.approx(5 / 9, abs=1e-12)


def test_ap_ranks_by_score_not_by_input_order():
    ap = average_precision(np.array([True, True, False]), np.array([0.7, 0.9, 0.8]), n_gt=3)
    assert ap == pytest.approx(5 / 9, abs=1e-12)


def test_ap_of_no_prediction_is_zero_and_of_no_ground_truth_is_refused():
    assert average_precision(np.zeros(0, bool), np.zeros(0), n_gt=4) == 0.0
    with pytest.raises(ValueError, match="n_gt"):
        average_precision(np.ones(2, bool), np.ones(2), n_gt=0)


def test_ap_of_every_threshold_at_once_equals_one_at_a_time():
    rng = np.random.default_rng(3)
    matched = rng.random((4, 5, 30)) < 0.5
    scores = rng.random(30)
    together = average_precision(matched, scores, n_gt=25)
    for index in np.ndindex(4, 5):
        assert together[index] == pytest.approx(average_precision(matched[index], scores, n_gt=25), abs=1e-15)


# --- steps 1 and 2 against the published loops, written out literally -------------------------------------------

def iou_matches_loop(ious, thresholds):
    """Step 1 as the published code loops: per threshold, per prediction, over IoU-sorted objects."""
    n_pred, n_gt = ious.shape
    pred_m = -np.ones((len(thresholds), n_pred))
    gt_m = -np.ones((len(thresholds), n_gt))
    for s, tau in enumerate(thresholds):
        for i in range(n_pred):
            for j in np.argsort(ious[i])[::-1]:
                if gt_m[s, j] > -1:
                    continue
                if ious[i, j] < tau:
                    break
                if ious[i, j] > tau:
                    gt_m[s, j], pred_m[s, i] = i, j
                    break
    return pred_m > -1, gt_m > -1


def pose_matches_loop(rot, trans, degs, cms):
    n_pred, n_gt = rot.shape
    pred_m = -np.ones((len(degs), len(cms), n_pred))
    gt_m = -np.ones((len(degs), len(cms), n_gt))
    for d, deg in enumerate(degs):
        for c, cm in enumerate(cms):
            for i in range(n_pred):
                for j in np.argsort(rot[i] + trans[i]):
                    if gt_m[d, c, j] > -1:
                        continue
                    if rot[i, j] > deg or trans[i, j] > cm:
                        continue
                    gt_m[d, c, j], pred_m[d, c, i] = i, j
                    break
    return pred_m > -1


@pytest.mark.parametrize("seed", range(20))
def test_iou_matching_equals_the_loop(seed):
    rng = np.random.default_rng(seed)
    ious = rng.choice([-1.0, 0.0, 0.1, 0.25, 0.5], size=(rng.integers(0, 6), rng.integers(0, 6)))
    ious = np.where(rng.random(ious.shape) < 0.5, rng.random(ious.shape), ious)  # ties and exact thresholds too
    fast = iou_matches(ious)
    slow = iou_matches_loop(ious, IOU_THRESHOLDS)
    np.testing.assert_array_equal(fast[0], slow[0])
    np.testing.assert_array_equal(fast[1], slow[1])


@pytest.mark.parametrize("seed", range(20))
def test_pose_matching_equals_the_loop(seed):
    rng = np.random.default_rng(100 + seed)
    shape = (rng.integers(0, 6), rng.integers(0, 6))
    rot = np.where(rng.random(shape) < 0.2, np.inf, rng.choice([2.0, 5.0, 10.0, 30.0], shape) * rng.random(shape) * 2)
    trans = np.where(np.isinf(rot), np.inf, rng.choice([1.0, 2.0, 5.0, 20.0], shape) * rng.random(shape) * 2)
    degs, cms = DEG_THRESHOLDS[::7], CM_THRESHOLDS[::3]
    np.testing.assert_array_equal(pose_matches(rot, trans, degs, cms), pose_matches_loop(rot, trans, degs, cms))


def test_an_iou_equal_to_the_threshold_does_not_match():
    pred, gt = iou_matches(np.array([[0.5]]), np.array([0.49, 0.5]))
    assert pred[:, 0].tolist() == [True, False] and gt[:, 0].tolist() == [True, False]


def test_the_higher_score_takes_the_better_object():
    # Prediction 0 (higher score) takes object 1 (0.7); prediction 1 then takes object 0 at 0.5 but not at 0.66.
    pred, gt = iou_matches(np.array([[0.6, 0.7], [0.65, 0.0]]), np.array([0.5, 0.66]))
    assert pred.tolist() == [[True, True], [True, False]]
    assert gt.tolist() == [[True, True], [False, True]]


def test_pose_matching_takes_the_closest_object_within_the_thresholds():
    # One prediction, two objects: (4 deg, 3 cm) and (1 deg, 1 cm); at 5 deg 2 cm only the second qualifies.
    rot, trans = np.array([[4.0, 1.0]]), np.array([[3.0, 1.0]])
    matched = pose_matches(rot, trans, np.array([0.5, 5.0]), np.array([2.0, 5.0]))
    assert matched[:, :, 0].tolist() == [[False, False], [True, True]]


# --- the whole protocol on one hand-made image ----------------------------------------------------------------------

def gt(t, R=I3):
    return GroundTruthObject("camera", R, np.array(t, float), CAMERA, symmetric=False)


def pred(score, t, R=I3):
    return PredictedObject("camera", score, R, np.array(t, float), CAMERA)


A, B, C = (0.0, 0.0, 1.0), (0.3, 0.0, 1.0), (0.0, 0.3, 1.0)
TURNED = y_rotation(np.radians(8.0))
FAR = (-1.5, 0.0, 3.0)


def hand_made_image():
    # A posed exactly (0.9), B turned 8 degrees (0.6), a detection far from everything (0.8); C is missed.
    gts = [gt(A), gt(B), gt(C)]
    preds = [pred(0.6, B, TURNED), pred(0.9, A), pred(0.8, FAR)]
    return gts, preds


def test_the_hand_made_image_meets_its_preconditions():
    gts, preds = hand_made_image()
    assert box_iou_3d(TURNED, B, CAMERA, I3, B, CAMERA) > 0.75
    for g in gts:
        args = (I3, np.array(FAR), CAMERA, g.rotation, g.translation_m, g.size_m)
        assert box_iou_3d(*args) == 0.0 and nocs_legacy_iou(*args, symmetric=False) < 0.1
    # Each real prediction's best legacy IoU is with its own object, so C stays unmatched, although the legacy
    # IoU of B's prediction with C, 42 cm away, is 0.61 (the legacy bug, docs/evaluation.md).
    for p, own in ((preds[0], 1), (preds[1], 0)):
        legacy = [nocs_legacy_iou(p.rotation, p.translation_m, p.size_m, g.rotation, g.translation_m, g.size_m,
                                  symmetric=False) for g in gts]
        assert int(np.argmax(legacy)) == own
    assert nocs_legacy_iou(TURNED, np.array(B), CAMERA, I3, np.array(C), CAMERA, symmetric=False) > 0.6


def test_the_hand_made_image_gives_the_known_aps():
    protocol = NocsProtocol()
    protocol.add_image(*hand_made_image())
    summary = protocol.summary()
    ap = summary["per_category"]["camera"]["ap"]
    # Ranked by score: A exact (0.9), far (0.8), B turned (0.6).
    # strict, 3 objects: at 5 deg only A -> T F F -> 1/3; at 10 deg T F T -> 5/9.
    assert ap["strict"]["5deg5cm"] == pytest.approx(1 / 3)
    assert ap["strict"]["10deg5cm"] == pytest.approx(5 / 9)
    # comparable: the far detection and the missed C leave (IoU 0.1 gate): T F of 2 -> 1/2; T T -> 1.
    for kind in ("legacy", "exact"):
        assert ap[f"comparable_{kind}"]["5deg5cm"] == pytest.approx(1 / 2)
        assert ap[f"comparable_{kind}"]["10deg5cm"] == pytest.approx(1.0)
        assert ap[f"comparable_{kind}"]["iou50"] == pytest.approx(5 / 9)  # IoU ranks T F T of 3 objects
    assert summary["per_category"]["camera"]["pose_n_ground_truth"] == {
        "comparable_legacy": 2, "comparable_exact": 2, "strict": 3}
    assert summary["mean"]["ap"] == summary["per_category"]["camera"]["ap"]


def test_a_prediction_without_a_pose_matches_nothing_but_counts():
    protocol = NocsProtocol()
    protocol.add_image([gt(A)], [pred(0.9, A), PredictedObject("camera", 0.95)])
    ap = protocol.summary()["per_category"]["camera"]["ap"]
    # The pose-less detection ranks first and is a false positive: F T of 1 -> precision 1/2 at recall 1.
    assert ap["strict"]["10deg5cm"] == pytest.approx(0.5)
    assert ap["comparable_exact"]["10deg5cm"] == pytest.approx(1.0)  # dropped by the IoU gate
    assert ap["comparable_exact"]["iou50"] == pytest.approx(0.5)


def test_categories_are_kept_apart_and_averaged_unweighted():
    protocol = NocsProtocol()
    can = GroundTruthObject("can", I3, np.array(B), np.array([0.07, 0.12, 0.07]), symmetric=True)
    # The can's only prediction is labelled camera: it is a camera false positive and the can is missed.
    protocol.add_image([gt(A), can], [pred(0.9, A), PredictedObject("camera", 0.5, I3, np.array(B), CAMERA)])
    summary = protocol.summary()
    assert summary["categories"] == ["camera", "can"]
    assert summary["per_category"]["can"]["ap"]["strict"]["10deg10cm"] == 0.0
    assert summary["per_category"]["camera"]["ap"]["strict"]["10deg10cm"] == pytest.approx(1.0)
    assert summary["mean"]["ap"]["strict"]["10deg10cm"] == pytest.approx(0.5)


def test_detections_of_a_category_without_ground_truth_are_counted_not_averaged():
    protocol = NocsProtocol()
    protocol.add_image([gt(A)], [pred(0.9, A), PredictedObject("mug", 0.7)])
    summary = protocol.summary()
    assert summary["categories"] == ["camera"]
    assert summary["detections_without_ground_truth"] == {"mug": 1}


def test_the_summary_is_independent_of_the_order_of_objects_in_an_image():
    gts, preds = hand_made_image()
    one, two = NocsProtocol(), NocsProtocol()
    one.add_image(gts, preds)
    two.add_image(gts[::-1], preds[::-1])
    a, b = one.summary()["per_category"]["camera"], two.summary()["per_category"]["camera"]
    assert a["ap"] == b["ap"]


# --- per-pair errors against the published arithmetic -------------------------------------------------------------
# The published code holds a pose as a 4x4 sRT whose 3x3 block carries the object's scale, a box as
# get_3d_bbox(size) corners in columns, and computes errors from R / cbrt(det) with arccos of a clipped cosine.

def published_corners(sRT, size):
    signs = np.array([[sx, sy, sz] for sx in (1, -1) for sy in (1, -1) for sz in (1, -1)])
    corners = (signs * np.asarray(size) / 2).T
    homogeneous = sRT @ np.vstack([corners, np.ones((1, 8))])
    return homogeneous[:3] / homogeneous[3]


def published_asymmetric_iou(sRT_1, sRT_2, size_1, size_2):
    b1, b2 = published_corners(sRT_1, size_1), published_corners(sRT_2, size_2)
    hi1, lo1, hi2, lo2 = b1.max(axis=0), b1.min(axis=0), b2.max(axis=0), b2.min(axis=0)
    overlap = np.minimum(hi1, hi2) - np.maximum(lo1, lo2)
    inter = 0.0 if overlap.min() < 0 else np.prod(overlap)
    return inter / (np.prod(hi1 - lo1) + np.prod(hi2 - lo2) - inter)


def published_iou(sRT_1, sRT_2, size_1, size_2, symmetric):
    if not symmetric:
        return published_asymmetric_iou(sRT_1, sRT_2, size_1, size_2)
    spins = []
    for i in range(20):
        Ry = np.eye(4)
        Ry[:3, :3] = y_rotation(2 * math.pi * i / 20)
        spins.append(published_asymmetric_iou(sRT_1 @ Ry, sRT_2, size_1, size_2))
    return max(0.0, *spins)


def published_rt_errors(sRT_1, sRT_2, symmetric):
    R1 = sRT_1[:3, :3] / np.cbrt(np.linalg.det(sRT_1[:3, :3]))
    R2 = sRT_2[:3, :3] / np.cbrt(np.linalg.det(sRT_2[:3, :3]))
    if symmetric:
        y1, y2 = R1 @ [0, 1, 0], R2 @ [0, 1, 0]
        cos = y1.dot(y2) / (np.linalg.norm(y1) * np.linalg.norm(y2))
    else:
        cos = (np.trace(R1 @ R2.T) - 1) / 2
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))), np.linalg.norm(sRT_1[:3, 3] - sRT_2[:3, 3]) * 100


def test_legacy_iou_and_pose_errors_agree_with_the_published_arithmetic_on_420_cases():
    """The project's metric sizes and rotations against the code's scaled sRT and normalised sizes."""
    rng = np.random.default_rng(47)
    worst = {"iou": 0.0, "rot": 0.0, "trans": 0.0}
    rotations = random_rotations(840, rng)
    for k in range(420):
        symmetric = bool(k % 3 == 0)
        R_pred, R_gt = rotations[2 * k], rotations[2 * k + 1]
        if k % 2:  # half the cases close to each other, where thresholds are decided
            R_pred = R_gt @ axis_angle_to_matrix(rng.normal(0, 0.1, 3))
        t_gt = rng.uniform([-0.3, -0.2, 0.5], [0.3, 0.2, 1.5])
        t_pred = t_gt + rng.normal(0, 0.03, 3)
        size_gt, size_pred = rng.uniform(0.03, 0.3, 3), rng.uniform(0.03, 0.3, 3)
        scale_gt, scale_pred = np.linalg.norm(size_gt), np.linalg.norm(size_pred)  # NOCS normalises by the diagonal
        sRT_gt, sRT_pred = np.eye(4), np.eye(4)
        sRT_gt[:3, :3], sRT_gt[:3, 3] = scale_gt * R_gt, t_gt
        sRT_pred[:3, :3], sRT_pred[:3, 3] = scale_pred * R_pred, t_pred
        ref_iou = published_iou(sRT_pred, sRT_gt, size_pred / scale_pred, size_gt / scale_gt, symmetric)
        ref_rot, ref_trans = published_rt_errors(sRT_pred, sRT_gt, symmetric)
        ours = nocs_legacy_iou(R_pred, t_pred, size_pred, R_gt, t_gt, size_gt, symmetric=symmetric)
        worst["iou"] = max(worst["iou"], abs(ours - ref_iou))
        # arccos (theirs) turns the cosine's rounding, a few ulp, into eps / sin(theta) radians; atan2 (ours) does
        # not: the difference is held to that bound.
        bound = np.degrees(8 * np.finfo(float).eps / max(np.sin(np.radians(ref_rot)), 1e-8))
        worst["rot"] = max(worst["rot"], abs(float(rotation_error_deg(R_pred, R_gt, symmetric)) - ref_rot) / bound)
        worst["trans"] = max(worst["trans"], abs(translation_error_cm(t_pred, t_gt) - ref_trans))
    assert worst["iou"] <= 1e-15 and worst["trans"] <= 1e-15
    assert worst["rot"] <= 1.0
