"""Write an evaluation report: metrics.json, metrics.md, curve plots and qualitative overlays.

Files written under ``out_dir`` (docs/evaluation.md describes each):

- ``metrics.json``: the summary dict, as is (UTF-8, indented, no NaN).
- ``metrics.md``: the markdown tables of shared/evaluation/table.py.
- ``accuracy_curves.png``, ``ap_curves.png``: accuracy / AP vs IoU, rotation and translation threshold.
- ``overlays/<name>.png``: one per :class:`fsnet.shared.evaluation.overlay.Overlay`.

Every file is written with :func:`fsnet.shared.files.write_atomic`, so that a report interrupted half
way never leaves a truncated file under a final name.
"""

from __future__ import annotations

import io
import json
from collections.abc import Callable, Iterable
from pathlib import Path

from fsnet.shared.evaluation.overlay import Overlay, draw_overlay
from fsnet.shared.evaluation.plots import plot_curves
from fsnet.shared.evaluation.table import markdown_report
from fsnet.shared.files import write_atomic


def _write(path: Path, data: bytes | str) -> Path:
    write_atomic(path, data)
    return path


def _png(draw: Callable[[io.BytesIO], object]) -> bytes:
    buffer = io.BytesIO()
    draw(buffer)
    return buffer.getvalue()


def write_report(summary: dict, out_dir: str | Path, overlays: Iterable[Overlay] = (),
                 title: str = "Evaluation") -> list[Path]:
    """Write the report files of ``summary`` (from ``PoseEvaluator.summary()``) into ``out_dir``.

    Args:
        summary: the JSON-able summary dict.
        out_dir: output directory, created if needed; existing report files are replaced.
        overlays: frames to draw; their names must be unique and usable as file stems.
        title: heading of metrics.md.
    Returns:
        The paths written, in the order above.
    Raises:
        ValueError: for a bad overlay name, before any file is written.
    """
    overlays = list(overlays)
    names = [o.name for o in overlays]
    for name in names:
        # Checked before anything is written, so that a bad name leaves no half-written report.
        if not name or "/" in name or "\\" in name or name.startswith(".") or names.count(name) > 1:
            raise ValueError(f"overlay name {name!r} is empty, repeated or not a plain file stem")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    text = json.dumps(summary, indent=1, allow_nan=False, ensure_ascii=False) + "\n"
    paths = [
        _write(out / "metrics.json", text),
        _write(out / "metrics.md", markdown_report(summary, title)),
    ]
    if summary["categories"]:
        for kind in ("accuracy", "ap"):
            paths.append(_write(out / f"{kind}_curves.png", _png(lambda f, k=kind: plot_curves(summary, f, kind=k))))
    if overlays:
        (out / "overlays").mkdir(exist_ok=True)
    for overlay in overlays:
        image = draw_overlay(overlay)
        png = _png(lambda f, im=image: im.save(f, format="PNG"))
        paths.append(_write(out / "overlays" / f"{overlay.name}.png", png))
    return paths
