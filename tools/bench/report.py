"""Printing and saving benchmark figures."""

from __future__ import annotations

import os
import platform
from pathlib import Path
from typing import Any

from fsnet.shared.files import write_json_atomic


def machine_description() -> dict[str, Any]:
    return {"machine": platform.machine(), "processor": platform.processor() or platform.machine(),
            "cpu_count": os.cpu_count(), "python": platform.python_version(), "system": platform.system()}


def write_json(path: Path | None, figures: dict[str, Any]) -> None:
    """Write ``figures`` as one flat JSON object (fsnet.shared.files.write_json_atomic)."""
    if path is None:
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(path, figures)


def percentile_ms(latencies_s: list[float], q: float) -> float:
    if not latencies_s:
        return float("nan")
    ordered = sorted(latencies_s)
    index = min(len(ordered) - 1, max(0, round(q / 100.0 * (len(ordered) - 1))))
    return 1e3 * ordered[index]
