"""Binary envelope for messages that carry arrays: a JSON header followed by raw array bytes.

Layout of one payload (all integers little-endian)::

    offset 0   4 bytes   magic b"FSN1"
    offset 4   4 bytes   uint32 header length L
    offset 8   L bytes   UTF-8 JSON header: {"kind": ..., "meta": {...},
                         "arrays": [{"name", "dtype", "shape", "offset", "nbytes"}, ...]}
    then                 the arrays' bytes, C order, each starting at a multiple of 64
                         bytes from the start of the payload (``offset`` is absolute)

Arrays are never pickled or base64-encoded. Decoding returns read-only NumPy views into the
payload buffer (no copy); callers that need to write copy explicitly.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from fsnet.shared.messages.errors import MessageDecodeError

MAGIC = b"FSN1"
_ALIGN = 64
_PREFIX = struct.Struct("<4sI")
#: dtypes allowed on the wire, always little-endian.
WIRE_DTYPES = frozenset({"|u1", "<u2", "<i4", "<u4", "<f4", "<f8", "|b1"})
#: The largest JSON header a receiver parses: a frame of MAX_OBJECTS objects needs about 75 KB, and a
#: bigger header is refused before parsing (550 KB of JSON cost 30-50 ms to parse on a 2-core machine).
_MAX_HEADER_BYTES = 256 * 1024


def _wire_dtype(array: np.ndarray) -> str:
    dt = array.dtype.newbyteorder("<") if array.dtype.byteorder == ">" else array.dtype
    code = dt.str
    if code not in WIRE_DTYPES:
        raise TypeError(f"dtype {array.dtype} cannot travel in a message (allowed: {sorted(WIRE_DTYPES)})")
    return code


@dataclass(frozen=True)
class Envelope:
    """A decoded envelope: message kind, its JSON metadata and its arrays (read-only views)."""

    kind: str
    meta: dict[str, Any]
    arrays: dict[str, np.ndarray]


def encode_envelope(kind: str, meta_json: str, arrays: Mapping[str, np.ndarray]) -> bytearray:
    """Pack a message kind, pre-serialised JSON metadata and named arrays into one buffer.

    Every array is copied exactly once, straight into the output buffer.
    """
    specs = []
    offset = 0  # relative to the start of the array section, fixed up below
    contiguous = {}
    for name, arr in arrays.items():
        a = np.ascontiguousarray(arr)
        if a.dtype.byteorder == ">":
            a = a.astype(a.dtype.newbyteorder("<"))
        contiguous[name] = a
        specs.append({"name": name, "dtype": _wire_dtype(a), "shape": list(a.shape),
                      "offset": offset, "nbytes": a.nbytes})
        offset += -(-a.nbytes // _ALIGN) * _ALIGN
    # The header size depends on the absolute offsets, which depend on the header size:
    # reserve room for offsets with a fixed-width placeholder, then pad to the alignment.
    arrays_json = json.dumps(specs, separators=(",", ":"))
    header_guess = f'{{"kind":{json.dumps(kind)},"meta":{meta_json},"arrays":{arrays_json}}}'
    slack = 16 * (len(specs) + 1)
    start = -(-(_PREFIX.size + len(header_guess) + slack) // _ALIGN) * _ALIGN
    for s in specs:
        s["offset"] += start
    header = f'{{"kind":{json.dumps(kind)},"meta":{meta_json},"arrays":{json.dumps(specs, separators=(",", ":"))}}}'
    header_bytes = header.encode()
    assert _PREFIX.size + len(header_bytes) <= start
    total = start + offset
    buf = bytearray(total)
    _PREFIX.pack_into(buf, 0, MAGIC, len(header_bytes))
    buf[_PREFIX.size:_PREFIX.size + len(header_bytes)] = header_bytes
    # Pad the header with spaces (valid JSON whitespace) rather than NULs, for readability in dumps.
    buf[_PREFIX.size + len(header_bytes):start] = b" " * (start - _PREFIX.size - len(header_bytes))
    view = memoryview(buf)
    for s in specs:
        a = contiguous[s["name"]]
        if a.nbytes:
            view[s["offset"]:s["offset"] + a.nbytes] = a.reshape(-1).view(np.uint8).data
    return buf


def decode_envelope(payload: bytes | bytearray | memoryview, expected_kind: str) -> Envelope:
    """Unpack an envelope, checking magic, header, kind and every array's bounds and dtype."""
    buf = memoryview(payload)
    if buf.nbytes < _PREFIX.size:
        raise MessageDecodeError("truncated", f"{expected_kind} payload has {buf.nbytes} bytes")
    magic, header_len = _PREFIX.unpack_from(buf, 0)
    if magic != MAGIC:
        raise MessageDecodeError("magic", f"{expected_kind} payload starts with {bytes(magic)!r}, not {MAGIC!r}")
    if header_len > _MAX_HEADER_BYTES:
        raise MessageDecodeError("header_size", f"{expected_kind} header of {header_len} bytes is over the "
                                 f"{_MAX_HEADER_BYTES}-byte limit")
    if _PREFIX.size + header_len > buf.nbytes:
        raise MessageDecodeError("truncated", f"{expected_kind} header of {header_len} bytes does not fit "
                                 f"a {buf.nbytes}-byte payload")
    try:
        header = json.loads(bytes(buf[_PREFIX.size:_PREFIX.size + header_len]))
        kind, meta, specs = header["kind"], header["meta"], header["arrays"]
    except (UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError) as e:
        raise MessageDecodeError("header", f"{expected_kind} header is not valid ({e!r})") from None
    if kind != expected_kind:
        raise MessageDecodeError("kind", f"expected a {expected_kind} message, got {kind!r}")
    if not isinstance(meta, dict) or not isinstance(specs, list):
        raise MessageDecodeError("header", f"{expected_kind} header has malformed meta or arrays")
    arrays = {}
    for spec in specs:
        name, arr = _array_from_spec(buf, spec, expected_kind)
        arrays[name] = arr
    return Envelope(kind=kind, meta=meta, arrays=arrays)


def _array_from_spec(buf: memoryview, spec: Any, kind: str) -> tuple[str, np.ndarray]:
    try:
        name = str(spec["name"])
        dtype = str(spec["dtype"])
        shape = tuple(int(d) for d in spec["shape"])
        offset = int(spec["offset"])
        nbytes = int(spec["nbytes"])
    except (KeyError, TypeError, ValueError) as e:
        raise MessageDecodeError("header", f"{kind} array spec {spec!r} is malformed ({e!r})") from None
    if dtype not in WIRE_DTYPES:
        raise MessageDecodeError("dtype", f"{kind} array {name!r} has dtype {dtype!r}")
    dt = np.dtype(dtype)
    count = int(np.prod(shape, dtype=np.int64))
    if any(d < 0 for d in shape) or count * dt.itemsize != nbytes:
        raise MessageDecodeError("shape", f"{kind} array {name!r}: shape {shape} x {dt} != {nbytes} bytes")
    if offset < 0 or offset + nbytes > buf.nbytes:
        raise MessageDecodeError("truncated", f"{kind} array {name!r} at bytes {offset}..{offset + nbytes} "
                                 f"lies outside a {buf.nbytes}-byte payload")
    arr = np.frombuffer(buf, dtype=dt, count=count, offset=offset).reshape(shape)
    if arr.flags.writeable:
        arr.flags.writeable = False
    return name, arr
