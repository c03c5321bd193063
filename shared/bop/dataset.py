"""Writing a whole split: render every scene not yet complete and hand it to the BOP writer."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from fsnet.shared.bop.writer import BopWriter
from fsnet.shared.render.frames import FrameRenderer


@dataclass
class DatasetReport:
    """Scenes written in this run, scenes found complete and skipped, frames written."""

    written: int = 0
    skipped: int = 0
    frames: int = 0


def write_dataset(renderer: FrameRenderer, writer: BopWriter, scenes: int, frames_per_scene: int,
                  on_scene: Callable[[int], None] | None = None) -> DatasetReport:
    """Render scenes ``0..scenes-1`` with ``frames_per_scene`` views each into ``writer``.

    Complete scenes are skipped without being rendered (resume); ``on_scene(scene_id)`` is
    called after each scene, written or skipped (a progress bar).
    """
    if scenes < 1 or frames_per_scene < 1:
        raise ValueError(f"need at least one scene and one frame per scene, got {scenes} and "
                         f"{frames_per_scene}")
    report = DatasetReport()
    for scene_id in range(scenes):
        if writer.is_complete(scene_id):
            report.skipped += 1
        else:
            views = (renderer.render(scene_id, view, seq=scene_id * frames_per_scene + view)
                     for view in range(frames_per_scene))
            report.frames += writer.write_scene(scene_id, renderer.scene(scene_id), views)
            report.written += 1
        if on_scene is not None:
            on_scene(scene_id)
    return report


__all__ = ["DatasetReport", "write_dataset"]
