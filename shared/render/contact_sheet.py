"""A contact sheet: a grid of frames with their visible masks and 3D boxes drawn, for a person to check.

Each tile shows the frame's RGB with every annotated object's visible mask tinted in its
own colour, the object's 3D box projected with the frame's intrinsics (edges along the
object's X, Y and Z axes in red, green and blue, so a wrong rotation shows at a glance),
and its category with the visible fraction. Boxes come from the annotations alone, so a
box that does not hug its mask is a label error.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from PIL import Image, ImageDraw

from fsnet.shared.geometry.boxes import box_corners_cam
from fsnet.shared.geometry.camera import project_points
from fsnet.shared.messages import Frame

_PALETTE = np.array([[230, 25, 75], [60, 180, 75], [255, 225, 25], [0, 130, 200], [245, 130, 48],
                     [145, 30, 180], [70, 240, 240], [240, 50, 230], [210, 245, 60], [250, 190, 212]],
                    dtype=np.float32)
#: Box edges join corners that differ in one index bit (corner order of docs/conventions.md):
#: bit 4 is the X extent, bit 2 the Y extent, bit 1 the Z extent.
_EDGES = [(i, i | bit, axis) for axis, bit in enumerate((4, 2, 1)) for i in range(8) if not i & bit]
_AXIS_COLOURS = [(255, 40, 40), (40, 255, 40), (60, 120, 255)]
_MASK_ALPHA = 0.45


def draw_frame(frame: Frame) -> Image.Image:
    """One annotated tile at the frame's resolution."""
    rgb = frame.rgb.astype(np.float32)
    for k, obj in enumerate(frame.meta.objects):
        sel = frame.mask == obj.instance_id
        rgb[sel] = (1 - _MASK_ALPHA) * rgb[sel] + _MASK_ALPHA * _PALETTE[k % len(_PALETTE)]
    image = Image.fromarray(np.clip(rgb, 0, 255).astype(np.uint8))
    draw = ImageDraw.Draw(image)
    K = frame.meta.intrinsics.matrix()
    for k, obj in enumerate(frame.meta.objects):
        corners = box_corners_cam(obj.rotation_matrix(), np.asarray(obj.translation_m),
                                  np.asarray(obj.size_m))
        if np.any(corners[:, 2] <= 0.01):
            continue  # a corner behind the camera has no image point
        uv = project_points(corners, K)
        for a, b, axis in _EDGES:
            draw.line([tuple(uv[a]), tuple(uv[b])], fill=_AXIS_COLOURS[axis], width=2)
        if obj.bbox_xyxy is not None:
            x1, y1 = obj.bbox_xyxy[:2]
            label = f"{obj.category} {obj.visible_fraction:.2f}"
            if obj.handle_visible is not None:
                label += " H" if obj.handle_visible else " h"
            draw.rectangle([x1 - 0.5, y1 - 12, x1 + 7 * len(label), y1 - 0.5],
                           fill=tuple(int(c) for c in _PALETTE[k % len(_PALETTE)]))
            draw.text((x1 + 1, y1 - 12), label, fill=(0, 0, 0))
    return image


def contact_sheet(frames: Sequence[Frame], columns: int = 4, tile_width: int = 320) -> np.ndarray:
    """A grid of annotated frames, ``columns`` wide, each scaled to ``tile_width`` pixels.

    Returns:
        (rows * tile_height, columns * tile_width, 3) uint8.
    """
    if not frames:
        raise ValueError("a contact sheet needs at least one frame")
    tiles = []
    for frame in frames:
        tile = draw_frame(frame)
        tile_height = round(tile.height * tile_width / tile.width)
        tiles.append(np.asarray(tile.resize((tile_width, tile_height), Image.Resampling.BILINEAR)))
    height = max(t.shape[0] for t in tiles)
    rows = -(-len(tiles) // columns)
    sheet = np.full((rows * height, columns * tile_width, 3), 255, dtype=np.uint8)
    for i, tile in enumerate(tiles):
        r, c = divmod(i, columns)
        sheet[r * height:r * height + tile.shape[0], c * tile_width:(c + 1) * tile_width] = tile
    return sheet


__all__ = ["contact_sheet", "draw_frame"]
