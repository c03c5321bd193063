"""The detector network: torchvision's FCOS over a MobileNetV3 feature pyramid, built without weights.

CONVENTIONS
- Input image: float32 (C, H, W) from :func:`image_tensor`: colour in [0, 1] (channels R, G, B) and/or
  depth in metres (0 = no measurement), stacked in the order of ``INPUT_CHANNELS[config.input]``;
  H, W are the frame's own. The network resizes it so its longer side is ``max_side_px``
  (torchvision's ``GeneralizedRCNNTransform``, bilinear), normalises it with the config's means and
  standard deviations, and answers in the frame's own pixels.
- Boxes: float (N, 4) xyxy pixels, x right, y down, (x1, y1) the top-left corner; labels int64 (N,)
  with ``label = category index`` in ``config.categories``.

Why FCOS: it is anchor-free (no anchor shapes to tune for six categories), its GroupNorm head trains
from scratch with small batches, and torchvision builds it around any backbone and head size;
docs/detection.md gives the measured comparison with SSDlite and Faster R-CNN that chose it.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn
from torchvision.models import mobilenet_v3_large, mobilenet_v3_small
from torchvision.models.detection import FCOS
from torchvision.models.detection.anchor_utils import AnchorGenerator
from torchvision.models.detection.backbone_utils import BackboneWithFPN
from torchvision.models.detection.fcos import FCOSHead

from fsnet.shared.detection.config import DetectorConfig

_TRUNKS = {"mobilenet_v3_small": mobilenet_v3_small, "mobilenet_v3_large": mobilenet_v3_large}
#: Strides of the pyramid levels (the trunk's 8, 16 and 32, and the max-pooled 64). FCOS assigns a
#: ground-truth box to the level whose anchor size s (= the stride) satisfies 4 s <= box side <= 8 s.
_STRIDES = (8, 16, 32, 64)


def _trunk(config: DetectorConfig) -> tuple[nn.Sequential, dict[str, str], list[int]]:
    """The MobileNetV3 feature layers, the names of the three returned stages and their channels."""
    features = _TRUNKS[config.backbone](weights=None, norm_layer=nn.BatchNorm2d).features
    if config.in_channels != 3:
        first = features[0][0]
        features[0][0] = nn.Conv2d(config.in_channels, first.out_channels, first.kernel_size, first.stride,
                                   first.padding, bias=False)
    # A block with ``_is_cn`` starts a new stride; the block before it is the last one at the old stride.
    starts = [i for i, block in enumerate(features) if getattr(block, "_is_cn", False)]
    last_at_stride = [starts[-2] - 1, starts[-1] - 1, len(features) - 1]
    names = {str(i): str(level) for level, i in enumerate(last_at_stride)}
    channels = [_out_channels(features[i]) for i in last_at_stride]
    return features, names, channels


def _out_channels(block: nn.Module) -> int:
    return next(m.out_channels for m in reversed(list(block.modules())) if isinstance(m, nn.Conv2d))


def _normalisation(config: DetectorConfig) -> tuple[list[float], list[float]]:
    means = {"rgb": list(config.rgb_mean), "depth": [config.depth_mean_m], "rgbd": [*config.rgb_mean,
                                                                                   config.depth_mean_m]}
    stds = {"rgb": list(config.rgb_std), "depth": [config.depth_std_m], "rgbd": [*config.rgb_std,
                                                                               config.depth_std_m]}
    return means[config.input], stds[config.input]


def build_detector(config: DetectorConfig) -> FCOS:
    """A randomly initialised detector of ``config`` (torch's default initialisation, seeded by the caller)."""
    features, names, channels = _trunk(config)
    backbone = BackboneWithFPN(features, names, channels, config.fpn_channels)
    anchors = AnchorGenerator(sizes=tuple((s,) for s in _STRIDES), aspect_ratios=((1.0,),) * len(_STRIDES))
    head = FCOSHead(config.fpn_channels, num_anchors=1, num_classes=config.num_classes,
                    num_convs=config.head_convs)
    mean, std = _normalisation(config)
    # Landscape or portrait, the longer side becomes max_side_px: torchvision scales by
    # min(min_size / short side, max_size / long side), and min_size = max_size makes the second bind.
    return FCOS(backbone, config.num_classes, min_size=config.max_side_px, max_size=config.max_side_px,
                image_mean=mean, image_std=std, anchor_generator=anchors, head=head,
                score_thresh=config.score_threshold, nms_thresh=config.nms_iou,
                detections_per_img=config.max_detections, topk_candidates=config.topk_candidates)


def image_tensor(rgb: np.ndarray | None, depth_m: np.ndarray | None, config: DetectorConfig) -> torch.Tensor:
    """The network input of one frame: float32 (C, H, W) (see CONVENTIONS).

    Args:
        rgb: uint8 (H, W, 3), needed when ``config.input`` reads colour.
        depth_m: float32 (H, W) metres, 0 = no measurement, needed when it reads depth.
    """
    planes = []
    if config.input in ("rgb", "rgbd"):
        if rgb is None or rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise ValueError(f"the {config.input} detector needs rgb as uint8 (H, W, 3), got "
                             f"{None if rgb is None else (rgb.dtype, rgb.shape)}")
        planes.append(torch.from_numpy(np.array(rgb, copy=True)).permute(2, 0, 1).float().div_(255.0))
    if config.input in ("depth", "rgbd"):
        if depth_m is None or depth_m.ndim != 2:
            raise ValueError(f"the {config.input} detector needs depth_m as (H, W) metres, got "
                             f"{None if depth_m is None else depth_m.shape}")
        if planes and planes[0].shape[1:] != depth_m.shape:
            raise ValueError(f"rgb {tuple(planes[0].shape[1:])} and depth_m {depth_m.shape} differ in size")
        planes.append(torch.from_numpy(np.array(depth_m, dtype=np.float32))[None])  # a copy: frames are read-only views
    return torch.cat(planes) if len(planes) > 1 else planes[0]
