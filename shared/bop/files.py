"""File I/O of BOP datasets: atomic writes, JSON in BOP's style, 8- and 16-bit PNGs.

Every write is :func:`fsnet.shared.files.write_atomic`, so a reader (or a resumed run) never sees a
half-written file. PNGs skip its fsyncs: a dataset has thousands, and at ~6 ms each (ext4) they
would cost about a third of the renderer's throughput; a power cut can therefore leave an image
empty, a kill cannot.
"""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from fsnet.shared.files import write_atomic

#: zlib level of written PNGs: 1 is ~4x faster than PIL's default 6 and ~15% larger.
PNG_COMPRESS_LEVEL = 1




def write_bop_json(path: Path, obj: Any) -> None:
    """JSON with sorted keys; a dict of per-image entries gets one image per line, like BOP's files."""
    if isinstance(obj, dict) and obj and all(isinstance(v, (list, dict)) for v in obj.values()):
        lines = [f"  {json.dumps(str(k))}: {json.dumps(v, sort_keys=True)}" for k, v in obj.items()]
        text = "{\n" + ",\n".join(lines) + "\n}\n"
    else:
        text = json.dumps(obj, indent=2, sort_keys=True) + "\n"
    write_atomic(path, text)


def read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"missing BOP file {path}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"BOP file {path} is not valid JSON ({e})") from None


def write_png_atomic(path: Path, image: np.ndarray, compress_level: int = PNG_COMPRESS_LEVEL) -> None:
    """Write (H, W) uint8/uint16 or (H, W, 3) uint8 as PNG (16-bit stays 16-bit); zlib level 0-9."""
    png = io.BytesIO()
    Image.fromarray(image).save(png, format="PNG", compress_level=compress_level)
    write_atomic(path, png.getvalue(), durable=False)


def read_image(path: Path) -> np.ndarray:
    """An 8-bit colour or grey image, or a 16-bit grey one, as a NumPy array (uint8 or uint16)."""
    try:
        with Image.open(path) as im:
            if im.mode in ("I;16", "I;16B", "I"):
                arr = np.asarray(im)
                if arr.min() < 0 or arr.max() > 65535:
                    raise ValueError(f"16-bit image {path} holds values outside 0..65535")
                return arr.astype(np.uint16)
            if im.mode not in ("L", "RGB"):
                im = im.convert("RGB")
            return np.asarray(im)
    except FileNotFoundError:
        raise FileNotFoundError(f"missing BOP image {path}") from None
    except OSError as e:
        raise ValueError(f"cannot read image {path} ({e})") from None


__all__ = ["PNG_COMPRESS_LEVEL", "read_image", "read_json", "write_bop_json", "write_png_atomic"]
