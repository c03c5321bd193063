"""Detections made elsewhere, read from the files the NOCS-family papers and the BOP challenge distribute.

``fsnet eval --detections PATH`` poses these instead of its own detector's boxes, so that a number can be set
beside a published table that was computed from the same detections. Two formats, told apart by the path:

- **A folder of NOCS Mask R-CNN results**, the per-image pickles that SPD, SGPA, DualPoseNet, GPV-Pose and
  HS-Pose evaluate from (object-deformnet ``evaluate.py`` reads them): ``results_<split>_<folder>_<MMMM>.pkl``
  (``results_test_scene_1_0000.pkl``, ``results_val_00000_0000.pkl``), each a dict with
  ``pred_class_ids`` (N,) NOCS class ids 1..6, ``pred_scores`` (N,), ``pred_bboxes`` (N, 4) integer
  ``(y1, x1, y2, x2)`` with ``y2``/``x2`` one past the last row/column (Matterport Mask R-CNN's
  ``extract_bboxes``), and ``pred_masks`` (H, W, N) bool. The image is scene ``N`` of folder ``scene_N`` or
  ``NNNNN``, image ``MMMM``: the numbering ``fsnet convert nocs`` gives the converted split. Every pickle is
  read through the restricted unpickler (shared/nocs/pickles.py), which runs nothing a pickle names.
- **A JSON file in the BOP challenge's detection format** (the ``default_detections`` of BOP 2022 on): a list
  of records ``{"scene_id", "image_id", "category_id", "score", "bbox": [x, y, w, h], "segmentation": COCO RLE,
  "time"}``, ``segmentation`` and ``time`` optional, ``category_id`` the dataset's ``obj_id``, which the
  ``--category-map`` maps to a category. Detections of objects the map leaves out are not among the evaluated
  categories: they are skipped and counted. A record may give ``"category"`` (a category name) instead of
  ``category_id``, for a dataset this project wrote.

Boxes come out as ``bbox_xyxy`` in pixel-edge coordinates (shared/geometry/boxes.py), masks as (H, W) bool.
Every malformed file or record raises :class:`DetectionFileError` naming the file and the entry.
"""

from __future__ import annotations

import json
import re
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fsnet.shared.bop.reader import ObjectMapping
from fsnet.shared.categories import CATEGORIES
from fsnet.shared.messages.images import rle_to_mask
from fsnet.shared.nocs.layout import CLASS_CATEGORIES, NocsFileError
from fsnet.shared.nocs.pickles import restricted_load

#: NOCS Mask R-CNN result names: split (may hold underscores), scene folder, image number.
_NOCS_RESULT = re.compile(r"^results_(?P<split>.+)_(?:scene_(?P<real>\d+)|(?P<camera>\d{5}))_(?P<image>\d{4})\.pkl$")


class DetectionFileError(ValueError):
    """A detections file or record that is missing or malformed; the message names it."""


@dataclass(frozen=True, eq=False)
class ExternalDetection:
    """One detection read from a file.

    Attributes:
        category: its category.
        score: its confidence.
        bbox_xyxy: its 2D box, pixels.
        mask: (H, W) bool instance mask, or None when the file gives none.
    """

    category: str
    score: float
    bbox_xyxy: tuple[float, float, float, float]
    mask: np.ndarray | None = None


@dataclass
class DetectionCounts:
    """What reading the detections of the evaluated images found.

    Attributes:
        images_without_entry: evaluated images the file has no entry for (posed with no detection).
        unmapped: detections of objects the category map leaves out, by obj_id (BOP files).
    """

    images_without_entry: int = 0
    unmapped: Counter = field(default_factory=Counter)


class DetectionFiles:
    """The detections of a data set's images, read on request, one image at a time.

    Args:
        path: a folder of NOCS Mask R-CNN result pickles, or a BOP detections JSON file.
        category_map: obj_id -> mapping, for a BOP file whose records give ``category_id``.
    Raises:
        DetectionFileError: for a missing path, a folder without result pickles, or a JSON file that is not
            a list of detection records.
    """

    def __init__(self, path: Path, category_map: Mapping[int, ObjectMapping] | None = None):
        self.path = Path(path)
        self.counts = DetectionCounts()
        self._category_map = dict(category_map or {})
        if self.path.is_dir():
            self._pickles = _nocs_index(self.path)
            self._records: dict[tuple[int, int], list[tuple[int, dict]]] | None = None
        elif self.path.is_file():
            self._pickles = None
            self._records = _bop_index(self.path)
        else:
            raise DetectionFileError(f"--detections {self.path} does not exist")

    @property
    def n_images(self) -> int:
        """Images the file has an entry for."""
        return len(self._pickles if self._pickles is not None else self._records)

    def image(self, scene_id: int, im_id: int, height: int, width: int) -> list[ExternalDetection]:
        """The detections of one image of ``height`` x ``width`` pixels; none (and counted) where the file has
        no entry for it."""
        key = (scene_id, im_id)
        if self._pickles is not None:
            path = self._pickles.get(key)
            if path is None:
                self.counts.images_without_entry += 1
                return []
            return _nocs_detections(path, height, width)
        records = self._records.get(key)
        if records is None:
            self.counts.images_without_entry += 1
            return []
        out = []
        for index, record in records:
            category = self._category(index, record)
            if category is not None:
                out.append(_bop_detection(self.path, index, record, category, height, width))
        return out

    def _category(self, index: int, record: dict) -> str | None:
        if "category" in record:
            if record["category"] not in CATEGORIES:
                raise DetectionFileError(f"{self.path} record {index}: category {record['category']!r} is not one of "
                                         f"{list(CATEGORIES)}")
            return record["category"]
        obj_id = _integer(self.path, index, record, "category_id")
        mapping = self._category_map.get(obj_id)
        if mapping is None:
            if not self._category_map:
                raise DetectionFileError(f"{self.path} record {index} gives category_id {obj_id}: pass the "
                                         "--category-map that names the category of each obj_id")
            self.counts.unmapped[obj_id] += 1
            return None
        return mapping.category


def _nocs_index(folder: Path) -> dict[tuple[int, int], Path]:
    index: dict[tuple[int, int], Path] = {}
    for path in sorted(folder.iterdir()):
        match = _NOCS_RESULT.match(path.name)
        if match is None:
            continue
        scene = int(match["real"] if match["real"] is not None else match["camera"])
        key = (scene, int(match["image"]))
        if key in index:
            raise DetectionFileError(f"{folder}: {index[key].name} and {path.name} are both scene {key[0]} image "
                                     f"{key[1]}: keep one split's results per folder")
        index[key] = path
    if not index:
        raise DetectionFileError(f"--detections {folder} holds no NOCS Mask R-CNN result "
                                 "(results_<split>_<scene folder>_<MMMM>.pkl)")
    return index


def _nocs_detections(path: Path, height: int, width: int) -> list[ExternalDetection]:
    try:
        result = restricted_load(path)
    except NocsFileError as e:
        raise DetectionFileError(str(e)) from None
    if not isinstance(result, dict):
        raise DetectionFileError(f"{path} holds a {type(result).__name__}, not a Mask R-CNN result dict")
    missing = [k for k in ("pred_class_ids", "pred_scores", "pred_bboxes") if k not in result]
    if missing:
        raise DetectionFileError(f"{path} lacks {', '.join(missing)}")
    class_ids = np.asarray(result["pred_class_ids"]).reshape(-1)
    n = len(class_ids)
    if n == 0:
        return []
    scores = _numbers(path, result["pred_scores"], "pred_scores", (n,))
    boxes = _numbers(path, result["pred_bboxes"], "pred_bboxes", (n, 4))
    masks = result.get("pred_masks")
    if masks is not None:
        masks = np.asarray(masks)
        if masks.shape != (height, width, n):
            raise DetectionFileError(f"{path}: pred_masks has shape {masks.shape}, expected ({height}, {width}, {n}) "
                                     "for this image")
    out = []
    for i in range(n):
        category = CLASS_CATEGORIES.get(int(class_ids[i]))
        if category is None:
            raise DetectionFileError(f"{path}: pred_class_ids[{i}] is {class_ids[i]}, not a NOCS class id 1..6")
        y1, x1, y2, x2 = boxes[i]
        out.append(ExternalDetection(category, float(scores[i]), (float(x1), float(y1), float(x2), float(y2)),
                                     masks[:, :, i].astype(bool) if masks is not None else None))
    return out


def _bop_index(path: Path) -> dict[tuple[int, int], list[tuple[int, dict]]]:
    try:
        records = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise DetectionFileError(f"--detections {path} is not a readable JSON file ({e})") from None
    if not isinstance(records, list):
        raise DetectionFileError(f"{path} holds a JSON {type(records).__name__}, not a list of detection records")
    index: dict[tuple[int, int], list[tuple[int, dict]]] = {}
    for i, record in enumerate(records):
        if not isinstance(record, dict):
            raise DetectionFileError(f"{path} record {i} is not an object")
        key = (_integer(path, i, record, "scene_id"), _integer(path, i, record, "image_id"))
        index.setdefault(key, []).append((i, record))
    return index


def _bop_detection(path: Path, index: int, record: dict, category: str, height: int,
                   width: int) -> ExternalDetection:
    where = f"{path} record {index}"
    score = record.get("score")
    if not isinstance(score, int | float) or not np.isfinite(score):
        raise DetectionFileError(f"{where}: score must be a number, got {score!r}")
    box = _numbers(path, record.get("bbox"), f"record {index} bbox", (4,))
    x, y, w, h = box
    if w < 0 or h < 0:
        raise DetectionFileError(f"{where}: bbox [x, y, w, h] has a negative size {box.tolist()}")
    mask = None
    if record.get("segmentation") is not None:
        rle = record["segmentation"]
        if not isinstance(rle, dict) or "size" not in rle or "counts" not in rle:
            raise DetectionFileError(f"{where}: segmentation must be a COCO RLE {{'size', 'counts'}}")
        if list(rle["size"]) != [height, width]:
            raise DetectionFileError(f"{where}: segmentation size {rle['size']} is not the image's "
                                     f"[{height}, {width}]")
        try:
            mask = rle_to_mask(list(rle["size"]), rle["counts"])
        except (ValueError, TypeError) as e:
            raise DetectionFileError(f"{where}: segmentation is not a valid COCO RLE ({e})") from None
    return ExternalDetection(category, float(score), (float(x), float(y), float(x + w), float(y + h)), mask)


def _integer(path: Path, index: int, record: dict, key: str) -> int:
    value = record.get(key)
    if not isinstance(value, int) or isinstance(value, bool):
        raise DetectionFileError(f"{path} record {index}: {key} must be an integer, got {value!r}")
    return value


def _numbers(path: Path, value: Any, what: str, shape: tuple[int, ...]) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise DetectionFileError(f"{path}: {what} is not numeric") from None
    if arr.shape != shape or not np.all(np.isfinite(arr)):
        raise DetectionFileError(f"{path}: {what} must be {shape} finite numbers, got shape {arr.shape}")
    return arr


__all__ = ["DetectionCounts", "DetectionFileError", "DetectionFiles", "ExternalDetection"]
