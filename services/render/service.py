"""Wiring of the render service: settings -> shape source, frame renderer, zenoh session or BOP writer."""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path

from fsnet.services.render.settings import DatasetSettings, RenderSettings, SceneSettings
from fsnet.shared.bop.dataset import DatasetReport, write_dataset
from fsnet.shared.bop.files import write_png_atomic
from fsnet.shared.bop.reader import BopReader
from fsnet.shared.bop.writer import BopWriter
from fsnet.shared.render import (
    FrameRenderer,
    FrameSeeds,
    PyrenderBackend,
    SceneSampler,
    StreamReport,
    contact_sheet,
    stream_frames,
)
from fsnet.shared.shapes import ShapeSource
from fsnet.shared.transport import open_session

CONTACT_SHEET_FRAMES = 8


def build_renderer(settings: SceneSettings, *, source_id: str, worker: int = 0, views_per_scene: int = 1,
                   mesh_cache_size: int = 128) -> FrameRenderer:
    """A frame renderer for the settings; loads user meshes and samples scene 0 to fail early.

    Raises:
        ValueError: bad meshes (UserMeshError) or no object fitting on the table (NothingFitsError).
    """
    shapes = ShapeSource(settings.categories, split=settings.split, user_dir=settings.meshes,
                         units=settings.mesh_units, instances_per_category=settings.instances_per_category)
    intrinsics = settings.intrinsics()
    renderer = FrameRenderer(
        SceneSampler(settings.scene_config(), settings.categories, shapes.pick), intrinsics,
        FrameSeeds(settings.seed, worker), views_per_scene=views_per_scene, noise=settings.noise_config(),
        handle_min_pixels=settings.handle_min_pixels, source_id=source_id,
        backend=PyrenderBackend(intrinsics.width, intrinsics.height, mesh_cache_size=mesh_cache_size))
    renderer.scene(0)
    return renderer


def run_render(settings: RenderSettings, stop: threading.Event) -> StreamReport:
    """``fsnet render``: stream frames until --frames are out or ``stop`` is set."""
    renderer = build_renderer(settings, source_id=settings.source, worker=settings.worker,
                              views_per_scene=settings.views_per_scene,
                              mesh_cache_size=settings.mesh_cache_size)
    with open_session(settings) as session:
        return stream_frames(renderer, session, fps=settings.fps, frames=settings.frames, stop=stop,
                             log_every_s=settings.log_every_s)


def run_dataset(settings: DatasetSettings, on_scene: Callable[[int], None] | None = None) -> DatasetReport:
    """``fsnet dataset``: write (or resume) one split, then optionally its contact sheet."""
    renderer = build_renderer(settings, source_id=f"dataset-{settings.split}",
                              views_per_scene=settings.frames_per_scene)
    writer = BopWriter(settings.out, settings.split, settings.generation_record(), renderer.intrinsics,
                       depth_scale_mm=settings.depth_scale_mm, generation_defaults=settings.generation_defaults())
    report = write_dataset(renderer, writer, settings.scenes, settings.frames_per_scene, on_scene)
    if settings.contact_sheet:
        write_contact_sheet(settings.out, settings.split)
    return report


def write_contact_sheet(root: Path, split: str) -> Path:
    """Read back frames spread over the split and draw them into ``root/contact_sheet_<split>.png``."""
    reader = BopReader(root, split)
    count = min(CONTACT_SHEET_FRAMES, len(reader))
    frames = [reader[round(i * (len(reader) - 1) / max(count - 1, 1))] for i in range(count)]
    path = root / f"contact_sheet_{split}.png"
    write_png_atomic(path, contact_sheet(frames), compress_level=9)  # written once, looked at often
    return path
