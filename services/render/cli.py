"""``fsnet render``, ``fsnet dataset`` and ``fsnet bench render``.

The flags of render and dataset are generated from :class:`RenderSettings` and :class:`DatasetSettings`
(services/settings_cli.py), each also readable from ``FSNET_<NAME>`` (e.g. ``FSNET_CATEGORIES=mug,can``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from fsnet.services.errors import fail
from fsnet.services.render.settings import DatasetSettings, RenderSettings


def render(settings: RenderSettings) -> None:
    """Stream rendered RGB-D frames with exact labels on fsnet/frames/<source> over zenoh."""
    from fsnet.services.render.service import run_render
    from fsnet.shared.pipeline.signals import stop_event_on_signals

    try:
        report = run_render(settings, stop_event_on_signals())
    except (ValueError, RuntimeError) as e:
        raise fail(str(e)) from None
    typer.echo(f"published {report.frames} frames at {report.frames_per_s:.1f} frames/s")


def dataset(settings: DatasetSettings) -> None:
    """Write (or resume) a BOP-format dataset of rendered frames, with fsnet sidecars."""
    from tqdm import tqdm

    from fsnet.services.render.service import run_dataset

    with tqdm(total=settings.scenes, unit="scene", desc=f"{settings.split} scenes") as bar:
        try:
            report = run_dataset(settings, on_scene=lambda _scene: bar.update())
        except ValueError as e:  # bad meshes, nothing fits on the table, a mismatching or foreign dataset folder
            raise fail(str(e)) from None
        except KeyboardInterrupt:
            # The scene being written has no scene_gt.json yet: a rerun redoes it from scratch.
            raise fail(f"interrupted after {bar.n} of {settings.scenes} scenes; run the same command "
                       "again to resume", code=130) from None
    typer.echo(f"{settings.out}: {report.written} scenes written ({report.frames} frames), "
               f"{report.skipped} already complete")


def bench_render(
    frames: Annotated[int, typer.Option(min=5, help="frames per mode")] = 60,
    views_per_scene: Annotated[int, typer.Option(min=1, help="frames per scene")] = 4,
    width: Annotated[int, typer.Option(min=16, help="image width")] = 640,
    height: Annotated[int, typer.Option(min=16, help="image height")] = 480,
    json_path: Annotated[Path | None, typer.Option(
        "--json", help="also write the figures to PATH as flat JSON")] = None,
) -> None:
    """Service render path vs a bare pyrender loop over the same scenes (3-5 objects each)."""
    from fsnet.tools.bench.render import run_render_bench
    from fsnet.tools.bench.report import write_json

    figures = run_render_bench(frames=frames, views_per_scene=views_per_scene, width=width, height=height)
    typer.echo(f"{width}x{height}, {frames} frames, 3-5 objects, {views_per_scene} views per scene")
    typer.echo(f"bare pyrender (RGB + depth + segmentation): {figures['bare_fps']:6.1f} frames/s")
    typer.echo(f"service, visibility on : {figures['service_fps']:6.1f} frames/s  "
               f"ratio {figures['ratio']:.2f}")
    typer.echo(f"service, visibility off: {figures['service_fps_no_visibility']:6.1f} frames/s  "
               f"ratio {figures['ratio_no_visibility']:.2f}")
    write_json(json_path, figures)


__all__ = ["bench_render", "dataset", "render"]
