"""Where each file of a BOP dataset lives (docs/rendering.md, "BOP layout").

::

    DATASET/
      camera.json                    fx, fy, cx, cy, width, height, depth_scale
      models/models_info.json        per obj_id: diameter, min_*, size_* (mm), symmetries
      models/obj_OBJID.ply           meshes in mm (ours: in the fsnet canonical frame, +Y up)
      models/fsnet_models.json       mesh_id -> obj_id (ours)
      SPLIT/fsnet_split.json         generation settings of the split (ours; a resumed run must match)
      SPLIT/SCENEID/                 SCENEID and IMID: 6 digits, GTID: 6 digits
        scene_camera.json  scene_gt.json  scene_gt_info.json  scene_fsnet.json (ours)
        rgb/IMID.png  depth/IMID.png  mask/IMID_GTID.png  mask_visib/IMID_GTID.png

A scene is complete when ``scene_gt.json`` exists: the writer writes it last.
"""

from __future__ import annotations

from pathlib import Path

CAMERA_JSON = "camera.json"
SPLIT_JSON = "fsnet_split.json"
MODELS_DIR = "models"
MODELS_INFO_JSON = "models_info.json"
MODEL_IDS_JSON = "fsnet_models.json"
SCENE_CAMERA_JSON = "scene_camera.json"
SCENE_GT_JSON = "scene_gt.json"
SCENE_GT_INFO_JSON = "scene_gt_info.json"
SCENE_FSNET_JSON = "scene_fsnet.json"


def scene_dir(root: Path, split: str, scene_id: int) -> Path:
    return root / split / f"{scene_id:06d}"


def model_path(root: Path, obj_id: int) -> Path:
    return root / MODELS_DIR / f"obj_{obj_id:06d}.ply"


def rgb_path(scene: Path, im_id: int, ext: str = "png") -> Path:
    return scene / "rgb" / f"{im_id:06d}.{ext}"


def depth_path(scene: Path, im_id: int) -> Path:
    return scene / "depth" / f"{im_id:06d}.png"


def mask_path(scene: Path, im_id: int, gt_id: int, visible: bool) -> Path:
    return scene / ("mask_visib" if visible else "mask") / f"{im_id:06d}_{gt_id:06d}.png"


def is_complete(scene: Path) -> bool:
    return (scene / SCENE_GT_JSON).is_file()


__all__ = ["CAMERA_JSON", "MODELS_DIR", "MODELS_INFO_JSON", "MODEL_IDS_JSON", "SCENE_CAMERA_JSON",
           "SCENE_FSNET_JSON", "SCENE_GT_INFO_JSON", "SCENE_GT_JSON", "SPLIT_JSON", "depth_path",
           "is_complete", "mask_path", "model_path", "rgb_path", "scene_dir"]
