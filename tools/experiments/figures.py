"""The numbers the studies report, taken from an evaluation summary (docs/evaluation.md).

:func:`compact_figures` keeps, per category and for the mean over categories, the accuracies at the
evaluation's operating points, two more of the paper's (IoU90 and 2°2cm, recomputed from the
per-object records with the same pass rules), the mean errors, and the mean accuracy-vs-rotation
curve. Metrics are the exact-IoU ones; "mean" is the unweighted mean over the categories present.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from fsnet.tools.experiments.runner import RunResult

#: Operating points the evaluation does not tabulate, recomputed from the objects.
EXTRA_IOU: dict[str, float] = {"iou90": 0.90}
EXTRA_POSE: dict[str, tuple[float, float]] = {"2deg2cm": (2.0, 2.0)}


def _passes(record: dict, iou: float | None = None, deg_cm: tuple[float, float] | None = None) -> bool:
    if record.get("missing"):
        return False
    if iou is not None:
        value = record.get("iou_3d")
        return value is not None and value > iou
    rot, trans = record.get("rot_err_deg"), record.get("trans_err_cm")
    return rot is not None and trans is not None and rot <= deg_cm[0] and trans <= deg_cm[1]


def _extra_accuracy(objects: list[dict]) -> dict[str, float]:
    out = {name: sum(_passes(r, iou=tau) for r in objects) / len(objects) for name, tau in EXTRA_IOU.items()}
    out.update({name: sum(_passes(r, deg_cm=p) for r in objects) / len(objects) for name, p in EXTRA_POSE.items()})
    return out


def compact_figures(summary: dict) -> dict[str, Any]:
    """Per category and mean: ``accuracy`` (fractions), ``errors``, ``n_objects``; plus ``rot_curve``."""
    objects = summary.get("objects")
    if objects is None:
        raise ValueError("the summary lacks its per-object records (summary(include_objects=True))")
    per_category: dict[str, dict[str, Any]] = {}
    for category in summary["categories"]:
        block = summary["per_category"][category]
        accuracy = dict(block["accuracy"])
        accuracy.update(_extra_accuracy([r for r in objects if r["category"] == category]))
        per_category[category] = {"n_objects": block["n_objects"], "n_missing": block["n_missing"],
                                  "accuracy": accuracy, "errors": dict(block["errors"])}
    mean: dict[str, Any] | None = None
    if per_category:
        blocks = list(per_category.values())
        mean = {"n_objects": sum(b["n_objects"] for b in blocks), "n_missing": sum(b["n_missing"] for b in blocks),
                "n_categories": len(blocks),
                "accuracy": {k: _mean([b["accuracy"][k] for b in blocks]) for k in blocks[0]["accuracy"]},
                "errors": {k: _mean([b["errors"][k] for b in blocks]) for k in blocks[0]["errors"]}}
    rot_curve = {"thresholds_deg": list(summary["thresholds"]["rot_deg"]),
                 "accuracy": list(summary["mean"]["curves"]["rot_deg"]["accuracy"]) if summary["mean"] else []}
    return {"categories": list(summary["categories"]), "per_category": per_category, "mean": mean,
            "rot_curve": rot_curve}


def _mean(values: Sequence[float | None]) -> float | None:
    present = [v for v in values if v is not None and math.isfinite(v)]
    return math.fsum(present) / len(present) if present else None


def figure(figures: dict[str, Any], category: str | None, group: str, key: str) -> float | None:
    """One number: ``figure(f, "mug", "errors", "rot_err_deg_mean")``; ``category=None`` is the mean."""
    block = figures["mean"] if category is None else figures["per_category"].get(category)
    if block is None:
        return None
    return block[group].get(key)


def runs_by_row(results: Iterable[RunResult]) -> dict[str, list[RunResult]]:
    """Finished runs grouped by their ``row`` tag (the seeds of one table row together)."""
    out: dict[str, list[RunResult]] = {}
    for r in results:
        out.setdefault(r.tags["row"], []).append(r)
    return out


def values_on_test(runs: Sequence[RunResult], category: str | None, group: str, key: str) -> list[float | None]:
    """``figure(...)`` of every run's test split, one per run (None where it lacks the number)."""
    return [figure(r.figures["test"], category, group, key) for r in runs]


def mean_std(values: Sequence[float | None]) -> tuple[float | None, float | None, int]:
    """Mean, sample standard deviation (ddof 1; None for one value) and count of the present values."""
    present = [float(v) for v in values if v is not None and math.isfinite(v)]
    if not present:
        return None, None, 0
    m = math.fsum(present) / len(present)
    if len(present) < 2:
        return m, None, len(present)
    return m, math.sqrt(math.fsum((v - m) ** 2 for v in present) / (len(present) - 1)), len(present)


def format_value(mean: float | None, std: float | None = None, scale: float = 1.0, digits: int = 2) -> str:
    """``12.34`` or ``12.34 ± 0.56``; ``-`` when there is no value."""
    if mean is None:
        return "-"
    text = f"{mean * scale:.{digits}f}"
    return text if std is None else f"{text} ± {std * scale:.{digits}f}"


#: The paper's column order in its category tables (fsnet.shared.categories.CATEGORIES is another order).
PAPER_CATEGORY_ORDER: tuple[str, ...] = ("bottle", "bowl", "can", "camera", "laptop", "mug")
