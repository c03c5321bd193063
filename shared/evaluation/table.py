"""Markdown tables of an evaluation summary: per category and the mean, in the layout of the paper's tables.

Accuracies and APs are printed in percent with one decimal; errors in degrees and centimetres.
The input is the dict of :meth:`fsnet.shared.evaluation.accumulator.PoseEvaluator.summary`.
"""

from __future__ import annotations

from collections.abc import Callable

ACCURACY_COLUMNS: tuple[tuple[str, str], ...] = (
    ("iou25", "IoU25"), ("iou50", "IoU50"), ("iou75", "IoU75"), ("5deg2cm", "5°2cm"), ("5deg5cm", "5°5cm"),
    ("10deg2cm", "10°2cm"), ("10deg5cm", "10°5cm"), ("10deg10cm", "10°10cm"),
)


def _pct(x: float | None) -> str:
    return "–" if x is None else f"{100.0 * x:.1f}"


def _num(x: float | None, digits: int = 2) -> str:
    return "–" if x is None else f"{x:.{digits}f}"


def _table(summary: dict, header: list[str], row: Callable[[dict], list[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    for category in summary["categories"]:
        lines.append("| " + " | ".join([category, *row(summary["per_category"][category])]) + " |")
    if summary["mean"] is not None:
        lines.append("| " + " | ".join(["**mean**", *row(summary["mean"])]) + " |")
    return lines


def markdown_report(summary: dict, title: str = "Evaluation") -> str:
    """The three tables (accuracy, mean errors, legacy/AP comparison) as one markdown document."""
    acc_header = ["category", "objects", *[label for _, label in ACCURACY_COLUMNS]]
    err_header = ["category", "rot err mean (°)", "rot err median (°)", "trans err mean (cm)",
                  "trans err median (cm)", "size err (cm)", "size err (%)", "mean IoU", "missing"]
    cmp_header = ["category", "legacy IoU25", "legacy IoU50", "legacy IoU75", "AABB IoU50", "AP IoU50",
                  "AP IoU75", "AP 5°5cm", "AP 10°5cm", "AP 10°10cm"]

    def acc_row(b: dict) -> list[str]:
        return [str(b["n_objects"]), *[_pct(b["accuracy"][key]) for key, _ in ACCURACY_COLUMNS]]

    def err_row(b: dict) -> list[str]:
        e = b["errors"]
        return [_num(e["rot_err_deg_mean"]), _num(e["rot_err_deg_median"]), _num(e["trans_err_cm_mean"]),
                _num(e["trans_err_cm_median"]), _num(e["size_err_cm_mean"]), _pct(e["size_rel_err_mean"]),
                _num(e["iou_3d_mean"], 3), str(b["n_missing"])]

    def cmp_row(b: dict) -> list[str]:
        legacy, ap = b["accuracy_legacy_iou"], b["ap"]
        return [_pct(legacy["iou25"]), _pct(legacy["iou50"]), _pct(legacy["iou75"]),
                _pct(b["accuracy_aabb_iou"]["iou50"]), _pct(ap["iou50"]), _pct(ap["iou75"]), _pct(ap["5deg5cm"]),
                _pct(ap["10deg5cm"]), _pct(ap["10deg10cm"])]

    lines = [
        f"# {title}", "",
        f"{summary['n_objects']} objects. Accuracy (%) = share of ground-truth objects within the threshold; "
        "IoU is the exact IoU of the oriented boxes (maximum over spins about Y for symmetric objects); "
        "a missing pose fails every threshold. Definitions: docs/evaluation.md.", "",
        "## Accuracy (%)", "", *_table(summary, acc_header, acc_row), "",
        "## Errors", "", *_table(summary, err_header, err_row), "",
        "## For comparison with published tables (%)", "",
        "Legacy IoU: the NOCS code's value with its axis bug; AABB IoU: its axis-aligned fix; "
        "AP: NOCS-style average precision over score-ranked predictions.", "",
        *_table(summary, cmp_header, cmp_row), "",
    ]
    if summary.get("detection") is not None:
        lines += _detection_table(summary["detection"])
    if summary.get("nocs_protocol") is not None and summary["nocs_protocol"]["mean"] is not None:
        lines += _protocol_tables(summary["nocs_protocol"])
    return "\n".join(lines)


#: The NOCS protocol's pose-AP variants as the tables name them (shared/evaluation/nocs_protocol.py).
PROTOCOL_VARIANTS: tuple[tuple[str, str], ...] = (
    ("comparable_legacy", "comparable, legacy IoU (published tables)"),
    ("comparable_exact", "comparable, exact IoU"),
    ("strict", "strict, exact IoU"),
)


def _protocol_tables(protocol: dict) -> list[str]:
    """The published protocol's mAP: the mean of each variant, then each category in the published variant."""
    header = "| {} | " + " | ".join(label for _, label in ACCURACY_COLUMNS) + " |"
    rule = "|---|" + "|".join("---" for _ in ACCURACY_COLUMNS) + "|"

    def cells(ap: dict) -> str:
        return " | ".join(_pct(ap[key]) for key, _ in ACCURACY_COLUMNS)

    mean = protocol["mean"]
    lines = ["## NOCS protocol: mAP (%)", "",
             f"The published evaluation (compute_mAP) over {protocol['n_images']} images and {mean['n_predictions']} "
             "score-ranked predictions, false positives included. comparable: pose AP only over the predictions "
             f"and objects matched at 3D IoU {protocol['pose_iou_threshold']:g} (use_matches_for_pose, what "
             "published tables use); strict: over every prediction and every object. docs/evaluation.md.", "",
             header.format("mean over categories"), rule]
    lines += [f"| {label} | {cells(mean['ap'][key])} |" for key, label in PROTOCOL_VARIANTS]
    lines += ["", header.format("category (comparable, legacy IoU)"), rule]
    lines += [f"| {name} | {cells(protocol['per_category'][name]['ap']['comparable_legacy'])} |"
              for name in protocol["categories"]]
    return [*lines, ""]


def _detection_table(detection: dict) -> list[str]:
    """The 2D detector's COCO AP per category, and what the NOCS matching left over."""
    lines = [f"## 2D {detection.get('source', 'detector')}", "",
             f"COCO box AP (%) over every detection; poses above use those scoring at least "
             f"{detection['min_score']:g}, matched greedily by score (same category, 2D IoU >= 0.5): "
             f"{detection['missed']} objects missed, {detection['false_positives']} false positives.", "",
             "| category | objects | detections | AP50 | AP |", "|---|---|---|---|---|"]
    for name, c in detection["per_category"].items():
        lines.append(f"| {name} | {c['num_gt']} | {c['num_detections']} | {c['ap50']:.1f} | {c['ap']:.1f} |")
    lines += [f"| **mean** | | | {detection['mean_ap50']:.1f} | {detection['mean_ap']:.1f} |", ""]
    return lines
