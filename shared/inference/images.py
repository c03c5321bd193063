"""Decoding request images: base64 text, 16-bit depth PNGs, 8-bit colour PNG/JPEG and instance masks.

Every failure becomes a :class:`BadInput` (400: the bytes are not what they claim to be) or an
:class:`InvalidInput` (422: a valid image of the wrong kind or size). The image size is checked
against the intrinsics from the header, before any pixel is decompressed, so a small file
claiming a huge image costs nothing; the intrinsics themselves are held to the server's pixel
budget (:func:`check_pixel_budget`, 413) before any decoding. The encoders a client builds requests with
are in shared/messages/images.py.
"""

from __future__ import annotations

import base64
import binascii
import io
import warnings

import numpy as np
from PIL import Image

from fsnet.shared.inference.errors import BadInput, InvalidInput, PayloadTooLarge
from fsnet.shared.messages.images import rle_to_mask
from fsnet.shared.messages.pose import DetectionMask

_DEPTH_MODES = frozenset({"I;16", "I;16B", "I;16L", "I"})  # Pillow's names for 16-bit greyscale PNGs
_RGB_MODES = frozenset({"RGB", "RGBA", "L", "LA", "P"})
_MASK_MODES = frozenset({"1", "L", "P"})


class ImageTooLarge(PayloadTooLarge):
    slug, title = "image-too-large", "Image over the pixel budget"


def check_pixel_budget(width: int, height: int, max_pixels: int) -> None:
    """413 for an image of more than ``max_pixels`` (FSNET_MAX_IMAGE_PIXELS), before any decoding."""
    if width * height > max_pixels:
        raise ImageTooLarge(
            f"the images are {width}x{height} = {width * height} pixels; this server decodes at most {max_pixels} "
            "pixels per image (FSNET_MAX_IMAGE_PIXELS)")


def b64decode(text: str, what: str) -> bytes:
    """Strict base64 (standard alphabet, padding required); line breaks and spaces are ignored."""
    try:
        return base64.b64decode(text, validate=True)
    except (binascii.Error, ValueError):
        pass  # perhaps wrapped lines (MIME style): strip whitespace only then, it costs a copy of the text
    try:
        return base64.b64decode("".join(text.split()), validate=True)
    except (binascii.Error, ValueError) as e:
        raise BadInput(f"{what} is not valid base64 ({e})") from None


def _open(data: bytes, what: str, width: int, height: int) -> Image.Image:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            image = Image.open(io.BytesIO(data))
    except (Image.DecompressionBombError, Image.DecompressionBombWarning) as e:
        raise InvalidInput(f"{what} is too large an image ({e})") from None
    except Exception as e:  # Pillow raises many types for garbage bytes; every one means "not an image"
        raise BadInput(f"{what} is not a readable image ({type(e).__name__}: {e})") from None
    if image.size != (width, height):
        raise InvalidInput(f"{what} is {image.size[0]}x{image.size[1]} but the intrinsics say {width}x{height}")
    return image


def _pixels(image: Image.Image, what: str) -> np.ndarray:
    try:
        return np.asarray(image)
    except Exception as e:  # truncated or corrupt compressed data surfaces only when decoding pixels
        raise BadInput(f"{what} image data is corrupt ({type(e).__name__}: {e})") from None


def decode_depth_png(data: bytes, scale_m: float, width: int, height: int) -> np.ndarray:
    """(H, W) float32 z-depth in metres from a 16-bit PNG whose values are multiples of ``scale_m``."""
    image = _open(data, "depth", width, height)
    if image.format != "PNG" or image.mode not in _DEPTH_MODES:
        raise InvalidInput(f"depth must be a single-channel 16-bit PNG, got a {image.format} image "
                           f"in mode {image.mode}")
    pixels = _pixels(image, "depth")
    return pixels.astype(np.float32) * np.float32(scale_m)


def decode_color_image(data: bytes, width: int, height: int) -> np.ndarray:
    """(H, W, 3) uint8 RGB from a complete 8-bit PNG or JPEG of the image size (grey and palette images
    are expanded to RGB, alpha is dropped)."""
    image = _open(data, "rgb", width, height)
    if image.format not in ("PNG", "JPEG") or image.mode not in _RGB_MODES:
        raise InvalidInput(f"rgb must be an 8-bit PNG or JPEG, got a {image.format} image in mode {image.mode}")
    if image.format == "PNG" and (bits := _png_bit_depth(data)) > 8:  # Pillow opens 16-bit colour as RGB/RGBA
        raise InvalidInput(f"rgb must be an 8-bit PNG or JPEG, got a PNG with {bits} bits per channel")
    try:
        image.load()
    except Exception as e:
        raise BadInput(f"rgb image data is corrupt ({type(e).__name__}: {e})") from None
    return _pixels(image if image.mode == "RGB" else image.convert("RGB"), "rgb")


def _png_bit_depth(data: bytes) -> int:
    """Bits per channel from the IHDR chunk, which the PNG standard puts first (byte 24 of the file)."""
    if data[12:16] != b"IHDR":
        raise InvalidInput("rgb is not a standard PNG: its first chunk is not IHDR")
    return data[24]


def decode_mask(mask: DetectionMask, width: int, height: int, what: str) -> np.ndarray:
    """(H, W) bool instance mask of the image size from COCO RLE or a single-channel PNG; ``what`` names it."""
    if mask.rle is not None:
        if mask.rle.size != [height, width]:
            raise InvalidInput(f"{what}.rle is {mask.rle.size[1]}x{mask.rle.size[0]} but the intrinsics say "
                               f"{width}x{height}")
        try:
            return rle_to_mask(mask.rle.size, mask.rle.counts)
        except ValueError as e:
            raise InvalidInput(f"{what}.rle is not a valid COCO RLE ({e})") from None
    data = b64decode(mask.png_base64, f"{what}.png_base64")
    image = _open(data, f"{what}.png_base64", width, height)
    if image.format != "PNG" or image.mode not in _MASK_MODES:
        raise InvalidInput(f"{what}.png_base64 must be a single-channel 1- or 8-bit PNG, got a {image.format} image "
                           f"in mode {image.mode}")
    return _pixels(image, f"{what}.png_base64") != 0
