"""Reading the pickles NOCS releases (the ground-truth ``gts``) without running what a pickle may name.

A pickle is a program: ``pickle.load`` imports and calls any global it names (``os.system`` included).
:class:`RestrictedUnpickler` admits only the globals NumPy arrays, dtypes and scalars are rebuilt from;
dicts, lists, tuples, strings, numbers, booleans and None need no global, sets and frozensets are
admitted by name, and bytes as the latin-1 text protocols 0 to 2 carry them in (an empty one as ``bytes()``).
Anything else stops the load with :class:`UnsafePickleError` naming the global.

A gts pickle (NOCS detect_eval.py, read by object-deformnet preprocess/pose_data.py) is a dict per image
with ``gt_RTs`` (N, 4, 4), the poses with their scale (canonical.py), in the order of the image's instances
(ascending mask id, distractors left out), and optionally ``gt_class_ids`` (N,), ``gt_scales`` (N, 3) (the
models' NOCS extents) and ``handle_visibility`` or ``gt_handle_visibility`` (N,) (1: a mug's handle shows).
"""

from __future__ import annotations

import builtins
import io
import pickle
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fsnet.shared.nocs.layout import NocsFileError

#: The largest pickle read: a gts pickle is a few kilobytes.
MAX_PICKLE_BYTES = 16 * 2 ** 20


class UnsafePickleError(NocsFileError):
    """A pickle that names a global other than those NumPy arrays need."""


def _latin1_bytes(text: str, encoding: str = "utf-8") -> bytes:
    """What protocols 0 to 2 rebuild ``bytes`` with (``_codecs.encode(text, "latin1")``), no other codec."""
    if encoding not in ("latin1", "latin-1") or not isinstance(text, str):
        raise pickle.UnpicklingError(f"global _codecs.encode with {encoding!r} is not allowed (only latin1)")
    return text.encode("latin1")


def _empty_bytes(*args: Any) -> bytes:
    """What protocol 2 rebuilds an empty ``bytes`` (an empty array's data) with: ``bytes()``, and nothing else
    (``bytes(n)`` would allocate whatever size the pickle names)."""
    if args:
        raise pickle.UnpicklingError("global bytes with arguments is not allowed (only bytes() of an empty array)")
    return b""


def _numpy_globals() -> dict[tuple[str, str], Any]:
    # NumPy 2 moved numpy.core to numpy._core; pickles of either name the module they were written with.
    core = np._core if hasattr(np, "_core") else np.core
    allowed: dict[tuple[str, str], Any] = {("numpy", "ndarray"): np.ndarray, ("numpy", "dtype"): np.dtype}
    for package in ("numpy.core", "numpy._core"):
        allowed[(f"{package}.multiarray", "_reconstruct")] = core.multiarray._reconstruct
        allowed[(f"{package}.multiarray", "scalar")] = core.multiarray.scalar
        allowed[(f"{package}.numeric", "_frombuffer")] = core.numeric._frombuffer
    allowed[("_codecs", "encode")] = _latin1_bytes  # how bytes (an array's data) travel in protocols 0 to 2
    for module in ("builtins", "__builtin__"):  # Python 3 and Python 2 pickles
        allowed[(module, "set")] = builtins.set
        allowed[(module, "frozenset")] = builtins.frozenset
        allowed[(module, "bytes")] = _empty_bytes
    return allowed


class RestrictedUnpickler(pickle.Unpickler):
    """An unpickler whose ``find_class`` admits NumPy arrays, dtypes, scalars and plain containers only."""

    _ALLOWED = _numpy_globals()

    def find_class(self, module: str, name: str) -> Any:
        try:
            return self._ALLOWED[(module, name)]
        except KeyError:
            raise pickle.UnpicklingError(f"global {module}.{name} is not allowed (only NumPy arrays and plain "
                                         "containers are)") from None


def restricted_load(path: Path) -> Any:
    """Unpickle ``path`` through :class:`RestrictedUnpickler` (Python 2 pickles' strings read as latin-1).

    Raises:
        UnsafePickleError: the pickle names a global that is not allowed; nothing of it was run.
        NocsFileError: missing, too large, or not a readable pickle.
    """
    path = Path(path)
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        raise NocsFileError(f"missing pickle {path}") from None
    if size > MAX_PICKLE_BYTES:
        raise NocsFileError(f"pickle {path} is {size} bytes, more than the {MAX_PICKLE_BYTES} read")
    data = path.read_bytes()
    try:
        return RestrictedUnpickler(io.BytesIO(data), encoding="latin1").load()
    except pickle.UnpicklingError as e:
        if "is not allowed" in str(e):
            raise UnsafePickleError(f"pickle {path} refused: {e}") from None
        raise NocsFileError(f"pickle {path} is not a readable pickle ({e})") from None
    except (EOFError, ValueError, TypeError, AttributeError, IndexError, KeyError, MemoryError) as e:
        raise NocsFileError(f"pickle {path} is not a readable pickle ({type(e).__name__}: {e})") from None


@dataclass(frozen=True)
class GroundTruth:
    """The released ground truth of one image, entry i for the image's i-th instance.

    Attributes:
        sRT: (N, 4, 4) float64 NOCS poses with their scale, metres.
        class_ids: (N,) NOCS class ids, or None when the pickle has none.
        extents_nocs: (N, 3) the models' NOCS extents, or None.
        handle_visible: (N,) bool, or None when the pickle does not say.
    """

    sRT: np.ndarray
    class_ids: np.ndarray | None
    extents_nocs: np.ndarray | None
    handle_visible: np.ndarray | None


def _array(value: Any, path: Path, key: str, shape_tail: tuple[int, ...], n: int | None) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise NocsFileError(f"{path}: {key} is not numeric") from None
    if arr.ndim != 1 + len(shape_tail) or arr.shape[1:] != shape_tail or (n is not None and len(arr) != n):
        want = f"({n if n is not None else 'N'}{''.join(f', {d}' for d in shape_tail)})"
        raise NocsFileError(f"{path}: {key} has shape {arr.shape}, expected {want}")
    if not np.all(np.isfinite(arr)):
        raise NocsFileError(f"{path}: {key} holds a non-finite value")
    return arr


def read_ground_truth(path: Path) -> GroundTruth:
    """A gts pickle of one image (see the module docstring).

    Raises:
        UnsafePickleError, NocsFileError: an unsafe or unreadable pickle, or entries of the wrong shape.
    """
    raw = restricted_load(path)
    if not isinstance(raw, dict) or "gt_RTs" not in raw:
        raise NocsFileError(f"{path}: a gts pickle is a dict with gt_RTs, got {type(raw).__name__}")
    sRT = _array(raw["gt_RTs"], path, "gt_RTs", (4, 4), None)
    n = len(sRT)
    class_ids = _array(raw["gt_class_ids"], path, "gt_class_ids", (), n) if "gt_class_ids" in raw else None
    extents = _array(raw["gt_scales"], path, "gt_scales", (3,), n) if "gt_scales" in raw else None
    visibility_key = next((k for k in ("gt_handle_visibility", "handle_visibility") if k in raw), None)
    handle = (_array(raw[visibility_key], path, visibility_key, (), n) != 0) if visibility_key else None
    if class_ids is not None and not np.array_equal(class_ids, np.round(class_ids)):
        raise NocsFileError(f"{path}: gt_class_ids are not integers")
    return GroundTruth(sRT, None if class_ids is None else class_ids.astype(np.int64), extents, handle)


__all__ = ["MAX_PICKLE_BYTES", "GroundTruth", "RestrictedUnpickler", "UnsafePickleError", "read_ground_truth",
           "restricted_load"]
