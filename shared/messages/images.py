"""The image encodings of a request: a 16-bit depth PNG, an 8-bit colour PNG and instance masks.

What a client sends in ``EstimateRequest.depth``/``rgb`` (base64) or as the multipart ``depth``/``rgb`` files
(raw bytes), and in ``Detection.mask`` (COCO RLE or a PNG). The server's decoders, with their HTTP errors, are
in shared/inference/images.py; :func:`rle_to_mask` is the one RLE decoder, which detection files use too.
"""

from __future__ import annotations

import base64
import io
import warnings

import numpy as np
from PIL import Image
from pycocotools import mask as coco_mask

from fsnet.shared.messages.pose import DEFAULT_DEPTH_SCALE_M, DetectionMask, MaskRle

#: The largest value of a 16-bit depth PNG: the farthest depth it holds is this times its scale.
MAX_DEPTH_UNITS = 65535


def encode_depth_png(depth_m: np.ndarray, scale_m: float = DEFAULT_DEPTH_SCALE_M) -> bytes:
    """The 16-bit PNG of an (H, W) float z-depth in metres, in units of ``scale_m`` metres (rounded); NaN and
    values at or below 0 become 0 (no measurement), values beyond ``MAX_DEPTH_UNITS * scale_m`` that maximum."""
    units = np.clip(np.round(np.nan_to_num(depth_m) / scale_m), 0, MAX_DEPTH_UNITS).astype(np.uint16)
    buf = io.BytesIO()
    Image.fromarray(units).save(buf, format="PNG")
    return buf.getvalue()


def encode_color_png(rgb: np.ndarray) -> bytes:
    """The 8-bit PNG of an (H, W, 3) RGB image (any dtype whose values are 0..255)."""
    buf = io.BytesIO()
    Image.fromarray(np.asarray(rgb, dtype=np.uint8)).save(buf, format="PNG")
    return buf.getvalue()


def mask_rle(mask: np.ndarray) -> DetectionMask:
    """The COCO compressed RLE of an (H, W) mask (nonzero pixels show the object), as a request's ``Detection.mask``."""
    encoded = coco_mask.encode(np.asfortranarray(np.asarray(mask) != 0, dtype=np.uint8))
    return DetectionMask(rle=MaskRle(size=[int(v) for v in encoded["size"]], counts=encoded["counts"].decode("ascii")))


def mask_png(mask: np.ndarray) -> DetectionMask:
    """An (H, W) mask as a 1-bit PNG (nonzero pixels show the object), as a request's ``Detection.mask``."""
    buf = io.BytesIO()
    Image.fromarray(np.asarray(mask) != 0).save(buf, format="PNG")
    return DetectionMask(png_base64=base64.b64encode(buf.getvalue()).decode("ascii"))


def rle_to_mask(size: list[int] | tuple[int, int], counts: str | bytes | list[int]) -> np.ndarray:
    """(H, W) bool from COCO RLE: ``counts`` compressed (a string) or uncompressed (a list of run lengths).

    Raises:
        ValueError: for a size that is not two positive integers, or runs that do not cover the size exactly.
    """
    if len(size) != 2 or not all(isinstance(v, int) and v > 0 for v in size):
        raise ValueError(f"RLE size must be [height, width], two positive integers, got {size!r}")
    height, width = size
    if isinstance(counts, list):
        if not all(isinstance(v, int) and v >= 0 for v in counts) or sum(counts) != height * width:
            raise ValueError(f"uncompressed RLE counts must be non-negative run lengths summing to {height}x{width}")
        rle = coco_mask.frPyObjects({"size": [height, width], "counts": counts}, height, width)
    else:
        text = counts.encode("ascii") if isinstance(counts, str) else counts
        # pycocotools reads a compressed string without bounds checks: its runs are checked here first.
        if sum(_compressed_runs(text)) != height * width:
            raise ValueError(f"RLE counts do not cover the {height}x{width} mask exactly")
        rle = {"size": [height, width], "counts": text}
    with warnings.catch_warnings():  # pycocotools' own NumPy 2 deprecation, about its internals
        warnings.simplefilter("ignore", DeprecationWarning)
        return coco_mask.decode([rle])[:, :, 0].astype(bool)


def _compressed_runs(text: bytes) -> list[int]:
    """The run lengths of COCO's compressed RLE string (6 bits per character, offset 48, runs after the
    second stored as differences to the run two before), as pycocotools' ``rleFrString`` reads them."""
    runs: list[int] = []
    position = 0
    while position < len(text):
        value, shift, more = 0, 0, True
        while more:
            if position >= len(text):
                raise ValueError("RLE counts string ends inside a run")
            c = text[position] - 48
            if not 0 <= c < 64:
                raise ValueError(f"RLE counts string has a character outside COCO's alphabet at {position}")
            value |= (c & 0x1F) << (5 * shift)
            more = bool(c & 0x20)
            position += 1
            shift += 1
            if not more and c & 0x10:
                value |= -1 << (5 * shift)
        if len(runs) > 2:
            value += runs[-2]
        runs.append(value)
        if value < 0:
            raise ValueError("RLE counts string decodes to a negative run")
    return runs
