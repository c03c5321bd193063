"""docs/results.md's 2D detector section (tools/results_doc.py) from hand-written eval reports."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from fsnet.shared.evaluation.nocs_protocol import GroundTruthObject, NocsProtocol, PredictedObject
from fsnet.tools.results_doc import detector_section, protocol_section, robustness_table


def _report(folder: Path, accuracy: dict, run: dict, detection: dict | None = None,
            protocol: dict | None = None) -> None:
    folder.mkdir(parents=True)
    summary = {"mean": {"n_objects": 10, "accuracy": accuracy,
                        "errors": {"rot_err_deg_median": 5.0, "trans_err_cm_median": 1.0}}}
    if detection is not None:
        summary["detection"] = detection
    if protocol is not None:
        summary["nocs_protocol"] = protocol
    (folder / "metrics.json").write_text(json.dumps(summary))
    (folder / "run.json").write_text(json.dumps(run))


def _detection(ap50: dict[str, float], missed: int = 1) -> dict:
    per = {name: {"ap50": v, "ap": v / 2, "num_gt": 5, "num_detections": 6} for name, v in ap50.items()}
    mean = sum(ap50.values()) / len(ap50)
    return {"min_score": 0.5, "mean_ap50": mean, "mean_ap": mean / 2,
            "missed": missed, "false_positives": 2, "per_category": per}


def test_the_section_scores_the_detector_against_its_targets_and_the_ground_truth_boxes(tmp_path):
    run = {"data": "data/test", "detector": "/elsewhere/det"}
    _report(tmp_path / "gt", {"iou50": 0.90, "10deg5cm": 0.80, "5deg5cm": 0.60}, run)
    assert detector_section(tmp_path) == []  # no detector run: no section
    _report(tmp_path / "detector", {"iou50": 0.88, "10deg5cm": 0.76, "5deg5cm": 0.59}, run,
            _detection({"bottle": 99.0, "mug": 89.0}))
    lines = detector_section(tmp_path)
    text = "\n".join(lines)
    assert lines[0] == "## 2D detector"
    assert "| mean AP50 | ≥ 95 | 94.0 | no |" in lines
    assert "| bottle AP50 | ≥ 90 | 99.0 | yes |" in lines and "| mug AP50 | ≥ 90 | 89.0 | no |" in lines
    assert "| iou50 drop from ground-truth boxes (points) | ≤ 3 | 2.0 | yes |" in lines
    assert "| 10deg5cm drop from ground-truth boxes (points) | ≤ 3 | 4.0 | no |" in lines
    assert "1 objects missed, 2 false positives" in text and "off-family AP50" not in text
    assert "| bottle | 5 | 99.0 | 49.5 |" in lines

    # The off-family shapes add their columns; a category they lack reads as none.
    _report(tmp_path / "meshes-detector", {"iou50": 0.5, "10deg5cm": 0.4, "5deg5cm": 0.3}, run,
            _detection({"bottle": 80.0}))
    lines = detector_section(tmp_path)
    assert "| bottle | 5 | 99.0 | 49.5 | 5 | 80.0 | 40.0 |" in lines
    assert "| mug | 5 | 89.0 | 44.5 | 0 | - | - |" in lines
    assert lines[-2] == "| **mean** | | 94.0 | 47.0 | | 80.0 | 40.0 |"
    assert any(row.startswith("| meshes-detector: ") for row in robustness_table(tmp_path))

    # The validation split comes after them, in its own columns.
    _report(tmp_path / "val-detector", {"iou50": 0.8, "10deg5cm": 0.7, "5deg5cm": 0.5}, run,
            _detection({"bottle": 92.0, "mug": 86.0}))
    lines = detector_section(tmp_path)
    header = next(line for line in lines if line.startswith("| category |"))
    assert header.endswith("| off-family AP | validation objects | validation AP50 | validation AP |")
    assert "| mug | 5 | 89.0 | 44.5 | 0 | - | - | 5 | 86.0 | 43.0 |" in lines
    assert lines[-2] == "| **mean** | | 94.0 | 47.0 | | 80.0 | 40.0 | | 89.0 | 44.5 |"


def test_the_protocol_section_gives_each_variant_of_each_box_source(tmp_path):
    run = {"data": "data/test"}
    assert protocol_section(tmp_path) == []
    eye = np.eye(3)
    protocol = NocsProtocol()
    # One exact prediction and one far false positive ranked above it: AP 1/2 everywhere but in the comparable
    # pose columns, which the IoU 0.1 gate rids of the false positive.
    t, size = np.array([0.0, 0.0, 1.0]), np.array([0.1, 0.1, 0.1])
    protocol.add_image([GroundTruthObject("camera", eye, t, size, symmetric=False)],
                       [PredictedObject("camera", 0.9, eye, t + [2.0, 0, 2], size),
                        PredictedObject("camera", 0.8, eye, t, size)])
    _report(tmp_path / "gt", {"iou50": 1.0}, run, protocol=protocol.summary())
    lines = protocol_section(tmp_path)
    assert lines[0] == "## The published protocol (mAP, %)"
    rows = [line for line in lines if line.startswith("| ground-truth boxes |")]
    assert rows[0] == ("| ground-truth boxes | comparable, legacy IoU (published tables) | 50.0 | 50.0 | 50.0 | 100.0 "
                       "| 100.0 | 100.0 | 100.0 | 100.0 |")
    assert rows[2] == "| ground-truth boxes | strict, exact IoU | " + " | ".join(["50.0"] * 8) + " |"
    assert not any(line.startswith("| detector boxes |") for line in lines)
