"""Native (C++, OpenMP) CPU kernels for 3DGC, built on first use with the system compiler.

The source is ``gcn3d_kernels.cpp`` next to this file. It has a plain C ABI and is loaded with
ctypes, so building it needs only ``g++`` (about a second), no torch headers and no new
dependency. The shared library is cached under ``$FSNET_KERNEL_CACHE`` (default
``~/.cache/fsnet/kernels``) keyed by the source, the compiler, the flags and the CPU's
instruction-set flags (the library is built with ``-march=native``). A machine without a compiler
gets ``None`` from :func:`load_kernels` and the callers use the pure-torch implementation.

The library links libgomp by name; torch's own libgomp is already loaded in the process under the
same soname, so both share one OpenMP runtime and thread pool (two pools would spin against each
other on a small CPU).
"""

from __future__ import annotations

import ctypes
import hashlib
import logging
import os
import platform
import shutil
import subprocess
import tempfile
import threading
from pathlib import Path

log = logging.getLogger(__name__)

SOURCE = Path(__file__).with_name("gcn3d_kernels.cpp")
ABI_VERSION = 1
_FLAGS = ["-O3", "-march=native", "-fopenmp", "-shared", "-fPIC", "-std=c++17"]

_lock = threading.Lock()
_loaded: ctypes.CDLL | None = None
_failed: str | None = None

_P = ctypes.c_void_p
_I64 = ctypes.c_int64
_INT = ctypes.c_int
_SIGNATURES = {
    "knn": [_P, _P, _I64, _I64, _I64, _I64, _INT, _P, _INT],
    "gcn_forward": [_P, _P, _P, _P, _P, _I64, _I64, _I64, _I64, _I64, _I64, _P, _P, _INT],
    "gcn_backward": [_P, _P, _P, _P, _I64, _I64, _I64, _I64, _I64, _I64, _P, _P, _P, _P, _P, _INT],
}


def _cpu_flags() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                return line
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _cache_dir() -> Path:
    root = os.environ.get("FSNET_KERNEL_CACHE")
    return Path(root) if root else Path.home() / ".cache" / "fsnet" / "kernels"


def _compiler() -> str | None:
    return os.environ.get("CXX") or shutil.which("g++") or shutil.which("c++")


def _build(compiler: str, target: Path) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    # Build under a temporary name, then rename: concurrent builders (DDP ranks) never see half a file.
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=target.parent)
    os.close(fd)
    try:
        cmd = [compiler, *_FLAGS, str(SOURCE), "-o", tmp]
        result = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        if result.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} failed:\n{result.stderr[-2000:]}")
        os.replace(tmp, target)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _declare(lib: ctypes.CDLL) -> None:
    for name, argtypes in _SIGNATURES.items():
        for suffix in ("f32", "f64"):
            fn = getattr(lib, f"fsnet_{name}_{suffix}")
            fn.argtypes = argtypes
            fn.restype = None
    lib.fsnet_kernels_abi_version.restype = ctypes.c_int


def load_kernels() -> ctypes.CDLL | None:
    """The kernel library, built if needed; ``None`` (logged once) where it cannot be built or loaded.

    ``FSNET_NATIVE=0`` disables it (the callers then use the pure-torch kernels).
    """
    global _loaded, _failed
    if os.environ.get("FSNET_NATIVE", "1") == "0":
        return None
    with _lock:
        if _loaded is not None or _failed is not None:
            return _loaded
        compiler = _compiler()
        if compiler is None:
            _failed = "no C++ compiler (g++) found"
        elif not SOURCE.is_file():
            _failed = f"kernel source {SOURCE} is not installed (package data)"
        else:
            key = hashlib.sha256()
            for part in (SOURCE.read_bytes(), compiler.encode(), " ".join(_FLAGS).encode(), _cpu_flags().encode()):
                key.update(part)
            target = _cache_dir() / f"gcn3d_kernels-{key.hexdigest()[:16]}.so"
            try:
                if not target.is_file():
                    _build(compiler, target)
                lib = ctypes.CDLL(str(target))
                _declare(lib)
                if lib.fsnet_kernels_abi_version() != ABI_VERSION:
                    raise RuntimeError("kernel ABI version mismatch")
                _loaded = lib
            except (OSError, RuntimeError, subprocess.TimeoutExpired, AttributeError) as exc:
                _failed = str(exc)
        if _failed is not None:
            log.warning("native 3DGC kernels unavailable (%s); using the pure-torch kernels", _failed)
        return _loaded


def unavailable_reason() -> str | None:
    """Why :func:`load_kernels` returned ``None``, once it has been called; ``None`` when it loaded."""
    return _failed
