"""Detection metrics: box IoU, NOCS-protocol matching and COCO AP, on cases with known answers."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from fsnet.shared.categories import CATEGORIES
from fsnet.shared.detection.metrics import (
    DetectionMatch,
    ImageDetections,
    box_iou_xyxy,
    detection_ap,
    match_detections,
)

BOX = [0.0, 0.0, 10.0, 10.0]
FAR = [100.0, 100.0, 110.0, 110.0]


def image(gt_boxes, gt_cats, det_boxes, det_cats, scores) -> ImageDetections:
    return ImageDetections(np.array(gt_boxes, float), gt_cats, np.array(det_boxes, float), det_cats, scores)


# --- box IoU -------------------------------------------------------------------------------------------------------

def test_iou_of_identical_disjoint_and_half_shifted_boxes():
    iou = box_iou_xyxy(np.array([BOX]), np.array([BOX, FAR, [5.0, 0.0, 15.0, 10.0]]))
    # The shifted box shares a 5 x 10 strip: 50 / (100 + 100 - 50) = 1/3.
    np.testing.assert_allclose(iou, [[1.0, 0.0, 1.0 / 3.0]], rtol=0, atol=1e-15)


def test_zero_area_boxes_have_iou_zero_without_warnings():
    line = [5.0, 0.0, 5.0, 10.0]   # zero width, inside BOX
    point = [3.0, 3.0, 3.0, 3.0]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        iou = box_iou_xyxy(np.array([line, point]), np.array([BOX, line, point]))
    np.testing.assert_array_equal(iou, np.zeros((2, 3)))


def test_iou_matrix_equals_a_double_loop_and_handles_empty_sides():
    rng = np.random.default_rng(3)

    def random_boxes(n):
        xy = rng.uniform(0, 50, (n, 2))
        return np.concatenate([xy, xy + rng.uniform(0, 30, (n, 2))], axis=1)

    a, b = random_boxes(7), random_boxes(5)

    def naive(p, q):
        iw = max(0.0, min(p[2], q[2]) - max(p[0], q[0]))
        ih = max(0.0, min(p[3], q[3]) - max(p[1], q[1]))
        union = (p[2] - p[0]) * (p[3] - p[1]) + (q[2] - q[0]) * (q[3] - q[1]) - iw * ih
        return iw * ih / union

    expected = np.array([[naive(p, q) for q in b] for p in a])
    assert np.count_nonzero(expected) > 0 and np.count_nonzero(expected == 0) > 0   # both kinds occur
    np.testing.assert_allclose(box_iou_xyxy(a, b), expected, rtol=1e-12, atol=0)
    assert box_iou_xyxy(a, np.zeros((0, 4))).shape == (7, 0)
    assert box_iou_xyxy(np.zeros((0, 4)), b).shape == (0, 5)


@pytest.mark.parametrize(("a", "b", "bad"), [
    (np.zeros((2, 3)), np.zeros((1, 4)), "a"),
    (np.zeros((2, 4)), np.array([[0.0, 0.0, np.nan, 1.0]]), "b"),
    (np.array([[5.0, 0.0, 1.0, 1.0]]), np.zeros((1, 4)), "a"),   # x2 < x1
])
def test_iou_rejects_bad_boxes_naming_the_argument(a, b, bad):
    with pytest.raises(ValueError, match=rf"^{bad}\b"):
        box_iou_xyxy(a, b)


# --- matching ------------------------------------------------------------------------------------------------------

def test_higher_score_takes_the_object_first_even_with_less_overlap():
    near = [1.0, 0.0, 11.0, 10.0]    # IoU 90 / 110 with BOX
    exact = BOX                      # IoU 1
    m = match_detections(np.array([BOX]), ["mug"], np.array([exact, near]), ["mug", "mug"], [0.4, 0.9])
    assert m == DetectionMatch(pairs=((1, 0),), unmatched_gt=(), false_positives=(0,))


def test_each_detection_takes_its_best_still_unmatched_object():
    left, right = [0.0, 0.0, 10.0, 10.0], [8.0, 0.0, 18.0, 10.0]
    det = [7.0, 0.0, 17.0, 10.0]     # IoU 90/110 with right, 30/170 with left
    m = match_detections(np.array([left, right]), ["can", "can"], np.array([det, left]), ["can", "can"],
                         [0.9, 0.8])
    assert m.pairs == ((0, 1), (1, 0)) and m.unmatched_gt == () and m.false_positives == ()


def test_a_category_mismatch_never_matches():
    m = match_detections(np.array([BOX]), ["bowl"], np.array([BOX]), ["camera"], [0.9])
    assert m == DetectionMatch(pairs=(), unmatched_gt=(0,), false_positives=(0,))


def test_iou_just_under_the_threshold_does_not_match_and_at_it_does():
    # Nested boxes of BOX: IoU = height / 10, exact in floating point at 5 (0.5).
    at, under = [0.0, 0.0, 10.0, 5.0], [0.0, 0.0, 10.0, 4.999]
    iou = box_iou_xyxy(np.array([at, under]), np.array([BOX]))[:, 0]
    assert iou[0] == 0.5 and iou[1] == pytest.approx(0.4999, abs=1e-12)
    assert match_detections(np.array([BOX]), ["mug"], np.array([under]), ["mug"], [1.0]).pairs == ()
    assert match_detections(np.array([BOX]), ["mug"], np.array([at]), ["mug"], [1.0]).pairs == ((0, 0),)
    assert match_detections(np.array([BOX]), ["mug"], np.array([at]), ["mug"], [1.0], iou_threshold=0.6).pairs == ()


def test_two_detections_on_one_object_give_one_pair_and_one_false_positive():
    m = match_detections(np.array([BOX]), ["laptop"], np.array([BOX, BOX]), ["laptop", "laptop"], [0.5, 0.5])
    # Equal scores: the earlier detection goes first.
    assert m == DetectionMatch(pairs=((0, 0),), unmatched_gt=(), false_positives=(1,))


def test_a_missed_object_is_unmatched():
    m = match_detections(np.array([BOX, FAR]), ["bottle", "bottle"], np.array([FAR]), ["bottle"], [0.3])
    assert m == DetectionMatch(pairs=((0, 1),), unmatched_gt=(0,), false_positives=())


def test_empty_inputs():
    none = np.zeros((0, 4))
    assert match_detections(none, [], none, [], []) == DetectionMatch((), (), ())
    assert match_detections(np.array([BOX]), ["mug"], none, [], []) == DetectionMatch((), (0,), ())
    assert match_detections(none, [], np.array([BOX, FAR]), ["mug", "can"], [0.1, 0.2]) == DetectionMatch(
        (), (), (0, 1))


@pytest.mark.parametrize(("kwargs", "bad"), [
    ({"gt_boxes_xyxy": np.zeros((1, 5))}, "gt_boxes_xyxy"),
    ({"det_boxes_xyxy": np.zeros(4)}, "det_boxes_xyxy"),
    ({"gt_categories": ["mug", "mug"]}, "gt_categories"),
    ({"det_categories": []}, "det_categories"),
    ({"det_categories": ["teapot"]}, "det_categories"),
    ({"det_scores": [0.5, 0.5]}, "det_scores"),
    ({"det_scores": [np.inf]}, "det_scores"),
    ({"iou_threshold": 0.0}, "iou_threshold"),
])
def test_bad_arguments_raise_naming_the_argument(kwargs, bad):
    args = {"gt_boxes_xyxy": np.array([BOX]), "gt_categories": ["mug"], "det_boxes_xyxy": np.array([BOX]),
            "det_categories": ["mug"], "det_scores": [0.5]} | kwargs
    with pytest.raises(ValueError, match=rf"^{bad}\b"):
        match_detections(**args)


# --- COCO AP -------------------------------------------------------------------------------------------------------

def coco_101_point_ap(points: list[tuple[float, float]]) -> float:
    """COCO's AP from (recall, precision) points in ranked order: at each recall threshold r = 0, 0.01, ..., 1
    the highest precision reached at a recall >= r (0 if none), averaged over the 101 thresholds."""
    total = 0.0
    for i in range(101):
        r = i / 100
        total += max((p for rc, p in points if rc >= r), default=0.0)
    return total / 101


def test_perfect_detections_score_100_for_every_category():
    images = [image([BOX, FAR], ["bottle", "mug"], [BOX, FAR], ["bottle", "mug"], [0.9, 0.8]),
              image([FAR], ["bottle"], [FAR], ["bottle"], [0.7])]
    result = detection_ap(images)
    assert list(result.per_category) == ["bottle", "mug"]
    for c in result.per_category.values():
        assert (c.ap50, c.ap) == pytest.approx((100.0, 100.0))
    assert (result.mean_ap50, result.mean_ap) == pytest.approx((100.0, 100.0))
    assert (result.per_category["bottle"].num_gt, result.per_category["bottle"].num_detections) == (2, 2)
    assert result.detections_without_gt == {}


def test_tp_fp_tp_gives_the_101_point_interpolated_ap():
    # Ranked: TP (0.9), FP (0.8), TP (0.7) over 2 objects -> (recall, precision) (1/2, 1), (1/2, 1/2), (1, 2/3).
    expected = 100.0 * coco_101_point_ap([(0.5, 1.0), (0.5, 0.5), (1.0, 2.0 / 3.0)])
    assert expected == pytest.approx(100.0 * (51 + 50 * 2 / 3) / 101)   # thresholds 0..0.5 see 1, the rest 2/3
    images = [image([BOX], ["camera"], [BOX, FAR], ["camera", "camera"], [0.9, 0.8]),
              image([FAR], ["camera"], [FAR], ["camera"], [0.7])]
    c = detection_ap(images).per_category["camera"]
    assert c.ap50 == pytest.approx(expected, abs=1e-9)
    assert c.ap == pytest.approx(expected, abs=1e-9)   # exact boxes: every IoU threshold sees the same ranking


def test_a_category_with_ground_truth_but_no_detection_is_zero_and_in_the_mean():
    result = detection_ap([image([BOX, FAR], ["can", "bowl"], [BOX], ["can"], [0.9])])
    assert result.per_category["bowl"].ap50 == 0.0 and result.per_category["bowl"].num_detections == 0
    assert result.per_category["can"].ap50 == pytest.approx(100.0)
    assert result.mean_ap50 == pytest.approx(50.0) and result.mean_ap == pytest.approx(50.0)


def test_no_detection_at_all_gives_zero_without_calling_load_res():
    result = detection_ap([image([BOX], ["mug"], np.zeros((0, 4)), [], [])])
    assert result.per_category["mug"].ap50 == 0.0 and result.per_category["mug"].ap == 0.0
    assert (result.mean_ap50, result.mean_ap) == (0.0, 0.0)


def test_detections_of_a_category_without_ground_truth_are_out_of_the_means():
    # One laptop detection on an image with only a mug: laptop has no ground truth, COCO gives it -1.
    result = detection_ap([image([BOX], ["mug"], [BOX, FAR], ["mug", "laptop"], [0.9, 0.95])])
    assert list(result.per_category) == ["mug"]
    assert result.detections_without_gt == {"laptop": 1}
    assert (result.mean_ap50, result.mean_ap) == pytest.approx((100.0, 100.0))


def test_iou_between_0_5_and_0_75_counts_at_ap50_only():
    shifted = [2.0, 0.0, 12.0, 10.0]   # IoU 80 / 120 = 2/3: passes 0.50, 0.55, 0.60, 0.65 of the ten thresholds
    c = detection_ap([image([BOX], ["bottle"], [shifted], ["bottle"], [0.9])]).per_category["bottle"]
    assert c.ap50 == pytest.approx(100.0)
    assert 0.0 < c.ap < 100.0
    assert c.ap == pytest.approx(100.0 * 4 / 10)


def test_more_than_100_detections_of_a_category_in_an_image_are_cut_at_100():
    # The object's true positive ranks 101st: COCO drops it, so the category scores 0.
    decoys = [[200.0 + i, 0.0, 205.0 + i, 5.0] for i in range(100)]
    images = [image([BOX], ["can"], decoys + [BOX], ["can"] * 101, [0.9] * 100 + [0.1])]
    assert detection_ap(images).per_category["can"].ap50 == 0.0


def test_pycocotools_prints_nothing(capsys):
    detection_ap([image([BOX], ["mug"], [BOX], ["mug"], [0.9])])
    assert capsys.readouterr().out == ""


def test_the_category_names_are_the_registry_s():
    boxes = [[10.0 * i, 0.0, 10.0 * i + 5.0, 5.0] for i in range(len(CATEGORIES))]
    result = detection_ap([image(boxes, list(CATEGORIES), boxes, list(CATEGORIES), [0.5] * len(CATEGORIES))])
    assert tuple(result.per_category) == CATEGORIES


def test_empty_input_and_bad_records_raise():
    with pytest.raises(ValueError, match="images"):
        detection_ap([])
    with pytest.raises(ValueError, match=r"^det_scores\b"):
        image([BOX], ["mug"], [BOX], ["mug"], [0.1, 0.2])
