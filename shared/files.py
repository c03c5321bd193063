"""Durable file writes: a file is replaced whole or not at all, and stays replaced after a crash.

:func:`write_atomic` writes to a temporary file in the same folder, fsyncs it, renames it over the
target and fsyncs the folder, so a reader (or a resumed run) never sees a half-written file and a
power cut right after the call does not undo it. The temporary name carries the process id and a
random part: concurrent writers (DDP ranks, a restarted process that is pid 1 again in a
container) never share one, and a stale one is recognisable as ``.<name>.tmp-<pid>-<random>``.
"""

from __future__ import annotations

import json
import os
import secrets
from pathlib import Path
from typing import Any


def temp_path(path: Path) -> Path:
    """A fresh hidden name beside ``path`` to build it under before renaming it into place."""
    return path.with_name(f".{path.name}.tmp-{os.getpid()}-{secrets.token_hex(4)}")


def fsync_dir(path: Path) -> None:
    """Make the renames in folder ``path`` durable (a rename is an entry of the folder, not of the file)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_atomic(path: Path, data: bytes | str, *, durable: bool = True) -> None:
    """Replace ``path`` with ``data`` (a str is written as UTF-8) atomically.

    ``durable=False`` skips both fsyncs: still whole or nothing after a kill, but not after a power
    cut. For files written by the thousand where each fsync would cost more than writing them.
    """
    path = Path(path)
    tmp = temp_path(path)
    try:
        with open(tmp, "wb") as f:
            f.write(data.encode() if isinstance(data, str) else data)
            f.flush()
            if durable:
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    if durable:
        fsync_dir(path.parent)


def write_json_atomic(path: Path, obj: Any) -> None:
    """``obj`` as indented JSON with sorted keys and a final newline, written with :func:`write_atomic`."""
    write_atomic(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")
