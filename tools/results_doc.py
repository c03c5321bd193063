"""docs/results.md from the reports of ``make results`` (one ``fsnet eval`` output folder per setting).

    python -m fsnet.tools.results_doc OUT_DIR DOC_PATH [TRAINING_NOTES [STUDIES_DIR]]

``OUT_DIR`` holds ``gt/``, ``jitter/``, ``clean/``, ``far/``, ``resting/``, ``detector/``, ``meshes/``,
``meshes-detector/`` and ``val-detector/`` (each with metrics.json, metrics.md, run.json and the curve PNGs;
a missing one leaves its rows out); the curves of ``gt`` are copied next to the document. ``STUDIES_DIR``
(docs/studies, filled by :mod:`fsnet.tools.experiments.publish`) adds the section of the paper's studies.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
from pathlib import Path

from fsnet.shared.evaluation.table import ACCURACY_COLUMNS, PROTOCOL_VARIANTS
from fsnet.tools.experiments.publish import studies_section

#: (folder, what the setting is) in the order of the robustness table.
SETTINGS = (
    ("gt", "ground-truth 2D boxes, sensor noise on (the main setting)"),
    ("jitter", "2D boxes jittered like training (shift ±10 %, scale 0.9–1.2): the detector-like setting"),
    ("clean", "ground-truth boxes, the same scenes rendered without sensor noise"),
    ("far", "ground-truth boxes, camera 1.2–2.0 m away (training saw 0.4–1.2 m)"),
    ("resting", "ground-truth boxes, half the objects in stable poses (on their side, back, upside down) and "
                "half touching a neighbour (the shipped model's training saw them upright and apart)"),
    ("detector", "boxes and categories from the shipped 2D detector (score >= 0.5), matched NOCS-style; a missed "
                 "object fails every threshold"),
    ("meshes", "ground-truth boxes, shapes from outside the procedural families (tools/off_family_meshes.py, "
               "rendered as user meshes)"),
    ("meshes-detector", "the off-family shapes with the 2D detector's boxes"),
)
#: The 2D detector's bar (issue 15): mean and per-category AP50 on the test split, and how far the pose
#: accuracy with its boxes (setting ``detector``) may fall below the ground-truth boxes' (``gt``), in points.
DETECTOR_MEAN_AP50, DETECTOR_CATEGORY_AP50 = 95.0, 90.0
DETECTOR_POSE_POINTS = (("iou50", 3.0), ("10deg5cm", 3.0), ("5deg5cm", 3.0))
#: (column label, output folder) of the splits whose detector AP is shown beside the test split's.
DETECTOR_SPLITS = (("off-family", "meshes-detector"), ("validation", "val-detector"))
#: The accuracy the shipped default model must reach on the main setting (gt), as (category or None for the
#: mean over categories, operating point, minimum fraction of objects): the project's acceptance bar
#: (issue 14), published as the "Targets" table of docs/results.md, which this module writes.
TARGETS = ((None, "iou50", 0.95), (None, "iou75", 0.65), (None, "10deg5cm", 0.90), (None, "5deg5cm", 0.75),
           ("camera", "10deg5cm", 0.80), ("laptop", "10deg5cm", 0.80))
POINTS = ("iou25", "iou50", "iou75", "5deg2cm", "5deg5cm", "10deg2cm", "10deg5cm", "10deg10cm")


PROJECT = Path(__file__).resolve().parents[1]


def _in_project(path: str) -> str:
    """A path inside the checkout relative to it (the shipped model resolves to an absolute path)."""
    return os.path.relpath(path, PROJECT) if Path(path).is_relative_to(PROJECT) else path


def _load(folder: Path) -> tuple[dict, dict] | None:
    if not (folder / "metrics.json").is_file():
        return None
    return json.loads((folder / "metrics.json").read_text()), json.loads((folder / "run.json").read_text())


def robustness_table(out_dir: Path) -> list[str]:
    lines = ["| setting | objects | IoU50 | 10°5cm | 5°5cm | rot err median (°) | trans err median (cm) |",
             "|---|---|---|---|---|---|---|"]
    for name, what in SETTINGS:
        loaded = _load(out_dir / name)
        if loaded is None:
            continue
        summary = loaded[0]["mean"]
        acc, err = summary["accuracy"], summary["errors"]
        lines.append(f"| {name}: {what} | {summary['n_objects']} | {100 * acc['iou50']:.1f} | "
                     f"{100 * acc['10deg5cm']:.1f} | {100 * acc['5deg5cm']:.1f} | {err['rot_err_deg_median']:.1f} | "
                     f"{err['trans_err_cm_median']:.2f} |")
    return lines


def targets_table(summary: dict) -> list[str]:
    lines = ["| target | required | reached | met |", "|---|---|---|---|"]
    for category, point, required in TARGETS:
        block = summary["mean"] if category is None else summary["per_category"].get(category)
        name = point if category is None else f"{category} {point}"
        if block is None:
            lines.append(f"| {name} | ≥ {100 * required:.0f} % | - | no object of the category |")
            continue
        reached = block["accuracy"][point]
        lines.append(f"| {name} | ≥ {100 * required:.0f} % | {100 * reached:.1f} % | "
                     f"{'yes' if reached >= required else f'no ({100 * (required - reached):.1f} points short)'} |")
    return lines


def detector_section(out_dir: Path) -> list[str]:
    """The 2D detector's targets and its AP per category on the test split, beside the other splits scored."""
    detector, gt = _load(out_dir / "detector"), _load(out_dir / "gt")
    if detector is None or gt is None:
        return []
    test = detector[0]["detection"]
    others = [(label, loaded[0]["detection"]) for label, folder in DETECTOR_SPLITS
              if (loaded := _load(out_dir / folder)) is not None]
    lines = ["## 2D detector", "",
             f"`{_in_project(detector[1]['detector'])}` on `{detector[1]['data']}` (every instance unseen in "
             "training) and, where run, on the off-family shapes and the validation split (docs/detection.md: "
             "the same recipe as the test split with another seed, 400 frames, to show how far the test "
             "split's margins carry). COCO box AP (%) through pycocotools over every "
             "detection the network keeps; the pose rows above use those scoring at least "
             f"{test['min_score']:g}: {test['missed']} objects missed, {test['false_positives']} false positives "
             "on the test split. Definitions: docs/detection.md.", "",
             "| target | required | reached | met |", "|---|---|---|---|"]

    def row(name: str, reached: float, required: float, higher: bool = True) -> str:
        met = reached >= required if higher else reached <= required
        return f"| {name} | {'≥' if higher else '≤'} {required:g} | {reached:.1f} | {'yes' if met else 'no'} |"

    lines.append(row("mean AP50", test["mean_ap50"], DETECTOR_MEAN_AP50))
    lines += [row(f"{name} AP50", c["ap50"], DETECTOR_CATEGORY_AP50) for name, c in test["per_category"].items()]
    for point, points in DETECTOR_POSE_POINTS:
        drop = 100 * (gt[0]["mean"]["accuracy"][point] - detector[0]["mean"]["accuracy"][point])
        lines.append(row(f"{point} drop from ground-truth boxes (points)", drop, points, higher=False))
    header = "| category | objects | AP50 | AP |" + "".join(f" {label} objects | {label} AP50 | {label} AP |"
                                                          for label, _ in others)
    lines += ["", header, "|---|---|---|---|" + "---|---|---|" * len(others)]
    for name, c in test["per_category"].items():
        cells = f"| {name} | {c['num_gt']} | {c['ap50']:.1f} | {c['ap']:.1f} |"
        for _, split in others:
            o = split["per_category"].get(name)
            cells += f" {o['num_gt']} | {o['ap50']:.1f} | {o['ap']:.1f} |" if o else " 0 | - | - |"
        lines.append(cells)
    mean = f"| **mean** | | {test['mean_ap50']:.1f} | {test['mean_ap']:.1f} |"
    lines += [mean + "".join(f" | {split['mean_ap50']:.1f} | {split['mean_ap']:.1f} |" for _, split in others), ""]
    return lines


def protocol_section(out_dir: Path) -> list[str]:
    """The published protocol's mean mAP with ground-truth boxes and with the detector's, in its three variants."""
    runs = [(name, _load(out_dir / folder)) for name, folder in (("ground-truth boxes", "gt"),
                                                                 ("detector boxes", "detector"))]
    runs = [(name, loaded[0]["nocs_protocol"]) for name, loaded in runs
            if loaded is not None and loaded[0].get("nocs_protocol", {}).get("mean") is not None]
    if not runs:
        return []
    lines = ["## The published protocol (mAP, %)", "",
             "The same estimates scored as the published evaluation code scores them (compute_mAP, "
             "docs/evaluation.md): AP over score-ranked predictions, false positives included. **comparable** "
             "computes pose AP only over the predictions and objects matched at 3D IoU 0.1, as every published "
             "table does (the legacy-IoU row is the one to set beside them); **strict** over every object. With "
             "ground-truth boxes every score is 1, so the ranking inside a category is the code's tie order.", "",
             "| boxes | variant | " + " | ".join(label for _, label in ACCURACY_COLUMNS) + " |",
             "|---|---|" + "|".join("---" for _ in ACCURACY_COLUMNS) + "|"]
    for name, protocol in runs:
        for key, label in PROTOCOL_VARIANTS:
            ap = protocol["mean"]["ap"][key]
            lines.append(f"| {name} | {label} | " + " | ".join(f"{100 * ap[k]:.1f}" for k, _ in ACCURACY_COLUMNS)
                         + " |")
    return [*lines, ""]


def write_results_doc(out_dir: Path, doc: Path, training_notes: Path | None = None,
                      studies: Path | None = None) -> Path:
    main = _load(out_dir / "gt")
    if main is None:
        raise FileNotFoundError(f"{out_dir / 'gt' / 'metrics.json'} is missing: run make results first")
    summary, run = main
    images = doc.parent / "images"
    images.mkdir(parents=True, exist_ok=True)
    for png in ("accuracy_curves.png", "ap_curves.png"):
        if (out_dir / "gt" / png).is_file():
            shutil.copyfile(out_dir / "gt" / png, images / f"results_{png}")
    overlay = sorted((out_dir / "gt" / "overlays").glob("*.png"))[:1]
    if overlay:
        shutil.copyfile(overlay[0], images / "results_overlay.png")
    table = (out_dir / "gt" / "metrics.md").read_text().split("\n", 1)[1]
    studies_lines = ([] if studies is None else
                     studies_section(studies, Path(os.path.relpath(studies, doc.parent)).as_posix()))
    parts = [
        "# Results",
        "",
        "The shipped default model on the fixed test split and its robustness variants"
        + (", then the paper's studies re-run with this project's code and data." if studies_lines else "."),
        "",
        f"Model `{run['model_version']}` (`{_in_project(run['checkpoint'])}`, weights SHA-256 `{run['sha256'][:16]}…`) "
        f"on the fixed test split `{run['data']}` ({run['frames']} frames, unseen instances, sensor noise on), each "
        f"pose averaged over {run.get('draws_per_object', 1)} draws as `fsnet serve` does by default. `make results` "
        "regenerates this page (the dataset recipes and commands are in the Makefile; `make studies` re-runs the "
        "studies first); "
        "`fsnet eval --checkpoint default --data data/test` reproduces the main table.",
        "",
        "## Targets",
        "",
        *targets_table(summary),
        "",
        "## Robustness",
        "",
        *robustness_table(out_dir),
        "",
        *detector_section(out_dir),
        *protocol_section(out_dir),
        "## Main table (ground-truth boxes)",
        table.strip(),
        "",
        "![accuracy curves](images/results_accuracy_curves.png)",
        "",
    ]
    if overlay:
        parts += ["![qualitative overlay: ground truth white, prediction blue, FVR green / red vectors]"
                  "(images/results_overlay.png)", ""]
    if training_notes is not None and training_notes.is_file():
        # The notes live in models/default/; their image links are relative to that folder.
        notes = training_notes.read_text().strip().replace("../../docs/images/", "images/")
        parts += ["## How the model was trained", "", notes, ""]
    parts += studies_lines
    doc.write_text("\n".join(parts) + "\n")
    return doc


if __name__ == "__main__":
    notes = Path(sys.argv[3]) if len(sys.argv) > 3 else None
    studies_dir = Path(sys.argv[4]) if len(sys.argv) > 4 else None
    print(write_results_doc(Path(sys.argv[1]), Path(sys.argv[2]), notes, studies_dir))  # noqa: T201
