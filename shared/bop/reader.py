"""Reading BOP datasets, ours or public, as :class:`fsnet.shared.messages.Frame` messages.

CONVENTIONS
- Output frames follow docs/conventions.md: metres, OpenCV camera, poses ``T_cam_from_obj``
  of the object's canonical frame (origin at the tight box centre, +Y up).
- Depth stays the file's uint16, with ``depth_scale_m = depth_scale / 1000`` (BOP's
  ``depth_scale`` is millimetres per unit). ``mask`` holds ``gt_id + 1`` for annotated
  objects and 0 elsewhere.

Our datasets carry ``scene_fsnet.json`` (category, size in metres, handle visibility) and
their models are already canonical. A public dataset needs a category map naming the
category of each ``obj_id`` to read, how its model axes map onto the canonical ones and, where
the category's rule does not hold for it, whether it is symmetric; the canonical origin is the
centre of the model's box from ``models_info.json``. Objects missing from the map are left out
(mask 0, like distractors).

Memory: a reader holds its image index (two integers per image) and the JSON files of one scene,
never frames: ``reader[i]`` reads frame i from disk.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fsnet.shared.bop import layout
from fsnet.shared.bop.files import read_image, read_json
from fsnet.shared.categories import Category, check_category
from fsnet.shared.geometry.boxes import bbox_xyxy_from_mask
from fsnet.shared.messages import Frame, FrameMeta, Intrinsics, ObjectAnnotation, make_frame
from fsnet.shared.messages.frame import colourless

_MM = 1000.0


@dataclass(frozen=True)
class ObjectMapping:
    """How a public dataset's object maps onto our categories.

    Attributes:
        category: its category.
        R_canonical_from_model: (3, 3) signed permutation taking model axes to canonical axes
            (e.g. BOP's Z-up models: model +Z -> canonical +Y). Identity by default.
        symmetric: whether its rotation is defined only up to a turn about canonical +Y, where the
            category's rule is wrong for it (a box-shaped can: False); None keeps the rule.
    """

    category: Category
    R_canonical_from_model: np.ndarray = field(default_factory=lambda: np.eye(3))
    symmetric: bool | None = None

    def __post_init__(self) -> None:
        R = np.asarray(self.R_canonical_from_model, dtype=np.float64)
        is_signed_permutation = (R.shape == (3, 3) and np.all(np.isin(R, (-1.0, 0.0, 1.0)))
                                 and np.all(np.abs(R).sum(axis=0) == 1)
                                 and np.all(np.abs(R).sum(axis=1) == 1))
        if not is_signed_permutation or not np.isclose(np.linalg.det(R), 1.0):
            raise ValueError("R_canonical_from_model must be a proper signed permutation matrix, "
                             f"got {R.tolist()}")
        if self.symmetric is not None and not isinstance(self.symmetric, bool):
            raise ValueError(f"symmetric must be true, false or absent, got {self.symmetric!r}")
        object.__setattr__(self, "R_canonical_from_model", R)


def load_category_map(path: Path) -> dict[int, ObjectMapping]:
    """Read a category map: ``{"1": "can", "5": {"category": "mug", "R_canonical_from_model": [[...]],
    "symmetric": false}}`` (docs/data-pipeline.md, "Public BOP datasets"); keys starting with ``_`` are
    comments.

    Raises:
        ValueError: naming the file and the bad entry.
    """
    raw = read_json(Path(path))
    if not isinstance(raw, dict):
        raise ValueError(f"category map {path} must be a JSON object of obj_id -> category")
    out = {}
    for key, value in raw.items():
        if key.startswith("_"):
            continue
        try:
            obj_id = int(key)
            if isinstance(value, str):
                out[obj_id] = ObjectMapping(check_category(value))
            else:
                unknown = set(value) - {"category", "R_canonical_from_model", "symmetric", "_comment"}
                if unknown:
                    raise ValueError(f"unknown keys {sorted(unknown)}")
                out[obj_id] = ObjectMapping(check_category(value["category"]),
                                            np.asarray(value.get("R_canonical_from_model", np.eye(3)), float),
                                            value.get("symmetric"))
        except (ValueError, KeyError, TypeError) as e:
            raise ValueError(f"category map {path}: entry {key!r}: {e}") from None
    return out


@dataclass(frozen=True)
class _Image:
    """Where one image lives: its scene folder and its image id."""

    scene: Path
    im_id: int


class BopReader:
    """Random access to the frames of one split of a BOP dataset.

    Args:
        root: the dataset folder (holding ``models/`` and the split folders).
        split: split folder, e.g. ``train``, ``test`` or ``train_pbr``.
        category_map: obj_id -> :class:`ObjectMapping`; required unless the dataset has our
            ``scene_fsnet.json`` sidecars, which then take precedence.
        source_id: ``FrameMeta.source_id`` of the frames.
        colour: read the colour images; False gives frames whose ``rgb`` is black at no memory
            cost (:func:`fsnet.shared.messages.frame.colourless`), for readers that never look at
            colour (pose training), which skips decoding a third of the pixels.

    Only complete scenes (with ``scene_gt.json``) are read. ``len(reader)`` frames, in
    (scene, image) order; ``reader[i]`` reads one.
    """

    def __init__(self, root: Path, split: str, category_map: Mapping[int, ObjectMapping] | None = None,
                 source_id: str = "bop", colour: bool = True):
        self.root = Path(root)
        self.split = split
        self.source_id = source_id
        self.category_map = dict(category_map or {})
        self.colour = colour
        split_dir = self.root / split
        if not split_dir.is_dir():
            raise FileNotFoundError(f"BOP split folder {split_dir} does not exist")
        self._scenes: dict[Path, dict[str, Any]] = {}
        # The index is two integers per image and one path per scene, so a reader of 300 000 frames
        # holds a few megabytes: frame i is image _im_ids[i] of scene _scene_dirs[k], with
        # _scene_starts[k] <= i < _scene_starts[k + 1].
        self._scene_dirs: list[Path] = []
        im_ids: list[np.ndarray] = []
        for scene in sorted(p for p in split_dir.iterdir() if p.is_dir() and p.name.isdigit()):
            if not layout.is_complete(scene):
                continue
            self._scene_dirs.append(scene)
            im_ids.append(np.sort(np.fromiter((int(k) for k in read_json(scene / layout.SCENE_GT_JSON)), np.int64)))
        if not self._scene_dirs:
            raise ValueError(f"BOP split {split_dir} holds no complete scene (no scene_gt.json)")
        self._im_ids = np.concatenate(im_ids)
        self._scene_starts = np.cumsum([0] + [len(ids) for ids in im_ids])
        if len(self._im_ids) == 0:
            raise ValueError(f"BOP split {split_dir} holds no image in its scene_gt.json files")
        has_sidecar = (self._scene_dirs[0] / layout.SCENE_FSNET_JSON).is_file()
        if not has_sidecar and not self.category_map:
            raise ValueError(f"{split_dir} has no fsnet sidecar (scene_fsnet.json): pass a category map "
                             "naming the category of each obj_id")
        info_path = self.root / layout.MODELS_DIR / layout.MODELS_INFO_JSON
        self._models_info = read_json(info_path) if info_path.exists() else {}

    def __len__(self) -> int:
        return len(self._im_ids)

    def __iter__(self) -> Iterator[Frame]:
        for i in range(len(self)):
            yield self[i]

    def image_key(self, index: int) -> tuple[int, int]:
        """``(scene_id, im_id)`` of frame ``index``, the BOP numbering detection files are keyed by."""
        scene, im_id = self.locate(index)
        return int(scene.name), im_id

    def _scene_files(self, scene: Path) -> dict[str, Any]:
        files = self._scenes.get(scene)
        if files is None:
            files = {name: read_json(scene / name) for name in
                     (layout.SCENE_GT_JSON, layout.SCENE_CAMERA_JSON, layout.SCENE_GT_INFO_JSON)}
            sidecar = scene / layout.SCENE_FSNET_JSON
            files[layout.SCENE_FSNET_JSON] = read_json(sidecar) if sidecar.is_file() else None
            self._scenes = {scene: files}  # frames come scene by scene: keep only the current one
        return files

    def scene_frames(self) -> dict[int, range]:
        """Scene id -> the indexes of its frames (consecutive, in image-id order), in scene order."""
        return {int(scene.name): range(int(self._scene_starts[k]), int(self._scene_starts[k + 1]))
                for k, scene in enumerate(self._scene_dirs)}

    def locate(self, index: int) -> tuple[Path, int]:
        """The scene folder and the image id of frame ``index``."""
        if not -len(self) <= index < len(self):
            raise IndexError(f"frame {index} of a {len(self)}-frame BOP split")
        index %= len(self)
        scene_index = int(np.searchsorted(self._scene_starts, index, side="right")) - 1
        return self._scene_dirs[scene_index], int(self._im_ids[index])

    def __getitem__(self, index: int) -> Frame:
        image = _Image(*self.locate(index))
        index %= len(self)
        files = self._scene_files(image.scene)
        key = str(image.im_id)
        camera = files[layout.SCENE_CAMERA_JSON][key]
        depth = read_image(layout.depth_path(image.scene, image.im_id))
        if depth.dtype != np.uint16:
            raise ValueError(f"depth image of scene {image.scene.name} image {image.im_id} is not 16-bit")
        rgb = self._read_rgb(image) if self.colour else colourless(*depth.shape)
        height, width = rgb.shape[:2]
        K = np.asarray(camera["cam_K"], dtype=np.float64).reshape(3, 3)
        intrinsics = Intrinsics(fx=K[0, 0], fy=K[1, 1], cx=K[0, 2], cy=K[1, 2], width=width, height=height)
        gts = files[layout.SCENE_GT_JSON][key]
        infos = files[layout.SCENE_GT_INFO_JSON].get(key, [{}] * len(gts))
        sidecar = files[layout.SCENE_FSNET_JSON]
        mask = np.zeros((height, width), dtype=np.uint8 if len(gts) <= 255 else np.uint16)
        objects = []
        for gt_id, (gt, info) in enumerate(zip(gts, infos, strict=True)):
            extra = sidecar[key][gt_id] if sidecar is not None else None
            annotation = self._annotation(image, gt_id, gt, info, extra, mask)
            if annotation is not None:
                objects.append(annotation)
        meta = FrameMeta(source_id=self.source_id, seq=index, stamp_ns=0, intrinsics=intrinsics,
                         depth_scale_m=float(camera.get("depth_scale", 1.0)) / _MM, objects=objects)
        return make_frame(meta, rgb, depth, mask)

    def _read_rgb(self, image: _Image) -> np.ndarray:
        for folder, ext in (("rgb", "png"), ("rgb", "jpg"), ("gray", "png"), ("gray", "tif")):
            path = image.scene / folder / f"{image.im_id:06d}.{ext}"
            if path.is_file():
                arr = read_image(path)
                if arr.dtype != np.uint8:
                    raise ValueError(f"colour image {path} is not 8-bit")
                return np.repeat(arr[..., None], 3, axis=2) if arr.ndim == 2 else arr
        raise FileNotFoundError(f"no rgb/ or gray/ image {image.im_id:06d} in {image.scene}")

    def _annotation(self, image: _Image, gt_id: int, gt: dict[str, Any], info: dict[str, Any],
                    extra: dict[str, Any] | None, mask: np.ndarray) -> ObjectAnnotation | None:
        obj_id = int(gt["obj_id"])
        R_m2c = np.asarray(gt["cam_R_m2c"], dtype=np.float64).reshape(3, 3)
        t_m2c = np.asarray(gt["cam_t_m2c"], dtype=np.float64) / _MM
        if extra is not None:
            category, mesh_id, size_m = extra["category"], extra["mesh_id"], extra["size_m"]
            R, t, handle_visible, symmetric = R_m2c, t_m2c, extra["handle_visible"], None
        elif obj_id in self.category_map:
            mapping = self.category_map[obj_id]
            model = self._models_info.get(str(obj_id))
            if model is None:
                info_path = self.root / layout.MODELS_DIR / layout.MODELS_INFO_JSON
                raise ValueError(f"obj_id {obj_id} is not in {info_path}")
            size_model = np.array([model["size_x"], model["size_y"], model["size_z"]]) / _MM
            centre_model = np.array([model["min_x"], model["min_y"], model["min_z"]]) / _MM + size_model / 2
            R_model_from_canonical = mapping.R_canonical_from_model.T
            R = R_m2c @ R_model_from_canonical
            t = t_m2c + R_m2c @ centre_model
            size_m = np.abs(mapping.R_canonical_from_model) @ size_model
            category, mesh_id, handle_visible = mapping.category, f"bop/obj_{obj_id:06d}", None
            symmetric = mapping.symmetric
        else:
            return None
        visible = read_image(layout.mask_path(image.scene, image.im_id, gt_id, visible=True)) > 0
        instance_id = gt_id + 1
        mask[visible & (mask == 0)] = instance_id
        box = bbox_xyxy_from_mask(visible)
        return ObjectAnnotation(
            instance_id=instance_id, category=category, mesh_id=mesh_id, rotation=R.tolist(),
            translation_m=np.asarray(t, dtype=np.float64).tolist(), size_m=np.asarray(size_m, float).tolist(),
            bbox_xyxy=list(box) if box is not None else None,
            visible_fraction=float(np.clip(info.get("visib_fract", 1.0 if box else 0.0), 0.0, 1.0)),
            visible_pixels=int(np.count_nonzero(visible)), handle_visible=handle_visible, symmetric=symmetric)


def _is_split_dir(path: Path) -> bool:
    return any(p.is_dir() and p.name.isdigit() for p in path.iterdir())


def bop_readers(path: Path, split: str | None = None, category_map: Mapping[int, ObjectMapping] | None = None,
                colour: bool = True) -> list[BopReader]:
    """A :class:`BopReader` for each split of a BOP dataset, in split-name order.

    Args:
        path: a dataset folder, or one split folder inside it.
        split: read only this split of a dataset folder; default every split folder that
            holds complete scenes.
        category_map, colour: see :class:`BopReader`.
    """
    path = Path(path)
    if not path.is_dir():
        raise FileNotFoundError(f"BOP dataset folder {path} does not exist")
    if _is_split_dir(path):
        return [BopReader(path.parent, path.name, category_map, source_id=f"bop-{path.name}", colour=colour)]
    names = [split] if split is not None else sorted(
        p.name for p in path.iterdir() if p.is_dir() and p.name != layout.MODELS_DIR and _is_split_dir(p))
    if not names:
        raise ValueError(f"{path} holds no BOP split folder with scenes")
    return [BopReader(path, name, category_map, source_id=f"bop-{name}", colour=colour) for name in names]


def read_bop_frames(path: Path, split: str | None = None,
                    category_map: Mapping[int, ObjectMapping] | None = None) -> Iterator[Frame]:
    """Every frame of a BOP dataset, in (split, scene, image) order (arguments as :func:`bop_readers`)."""
    for reader in bop_readers(path, split, category_map):
        yield from reader


__all__ = ["BopReader", "ObjectMapping", "bop_readers", "load_category_map", "read_bop_frames"]
