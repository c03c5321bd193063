"""``fsnet render``, ``fsnet dataset`` and ``fsnet bench render``: flags mirror the settings classes.

Every flag can also come from ``FSNET_<NAME>`` (e.g. ``FSNET_CATEGORIES=mug,can``); flags win.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from fsnet.services.errors import fail, settings_or_exit
from fsnet.services.zenoh_options import ZenohConnectOpt, ZenohListenOpt, ZenohModeOpt, zenoh_overrides

# --- flags shared by render and dataset (defaults live in services/render/settings.py) ---
SeedOpt = Annotated[int | None, typer.Option(help="master seed [default: 0]")]
SplitOpt = Annotated[str | None, typer.Option(
    help="train or test: their procedural instances never overlap [default: train]")]
CategoriesOpt = Annotated[str | None, typer.Option(help="comma-separated categories [default: all six]")]
MeshesOpt = Annotated[Path | None, typer.Option(help="user meshes: DIR/<category>/*.{obj,ply,glb,gltf,stl}")]
MeshUnitsOpt = Annotated[str | None, typer.Option(help="m, cm, mm or auto [default: auto]")]
MinObjectsOpt = Annotated[int | None, typer.Option(help="fewest objects per scene [default: 1]")]
MaxObjectsOpt = Annotated[int | None, typer.Option(help="most objects per scene [default: 5]")]
DistractorsOpt = Annotated[int | None, typer.Option(help="most clutter shapes per scene [default: 2]")]
WidthOpt = Annotated[int | None, typer.Option(help="image width [default: 640]")]
HeightOpt = Annotated[int | None, typer.Option(help="image height [default: 480]")]
FocalXOpt = Annotated[float | None, typer.Option("--fx", help="focal length x, px [default: REAL275 scaled]")]
FocalYOpt = Annotated[float | None, typer.Option("--fy", help="focal length y, px [default: REAL275 scaled]")]
CentreXOpt = Annotated[float | None, typer.Option("--cx", help="principal point x, px [default: REAL275]")]
CentreYOpt = Annotated[float | None, typer.Option("--cy", help="principal point y, px [default: REAL275]")]
MinDistanceOpt = Annotated[float | None, typer.Option(help="nearest camera distance, m [default: 0.4]")]
MaxDistanceOpt = Annotated[float | None, typer.Option(help="farthest camera distance, m [default: 1.2]")]
NoiseOpt = Annotated[bool | None, typer.Option("--depth-noise/--no-depth-noise",
                                               help="depth sensor model [default: on]")]


def _scene_flags(seed: Any, split: Any, categories: Any, meshes: Any, mesh_units: Any, min_objects: Any,
                 max_objects: Any, max_distractors: Any, width: Any, height: Any, fx: Any, fy: Any, cx: Any,
                 cy: Any, depth_noise: Any, min_distance_m: Any, max_distance_m: Any) -> dict[str, Any]:
    return {"seed": seed, "split": split, "categories": categories, "meshes": meshes,
            "mesh_units": mesh_units, "min_objects": min_objects, "max_objects": max_objects,
            "max_distractors": max_distractors, "width": width, "height": height, "fx": fx, "fy": fy,
            "cx": cx, "cy": cy, "depth_noise": depth_noise, "min_distance_m": min_distance_m,
            "max_distance_m": max_distance_m}


def render(
    source: Annotated[str | None, typer.Option(help="source id: frames go to fsnet/frames/<source>")] = None,
    worker: Annotated[int | None, typer.Option(help="worker index under one --seed [default: 0]")] = None,
    fps: Annotated[float | None, typer.Option(help="target frames/s, 0: unpaced [default: 0]")] = None,
    frames: Annotated[int | None, typer.Option(help="frames to publish [default: no limit]")] = None,
    views_per_scene: Annotated[int | None, typer.Option(help="frames per scene [default: 4]")] = None,
    seed: SeedOpt = None, split: SplitOpt = None, categories: CategoriesOpt = None, meshes: MeshesOpt = None,
    mesh_units: MeshUnitsOpt = None, min_objects: MinObjectsOpt = None, max_objects: MaxObjectsOpt = None,
    max_distractors: DistractorsOpt = None, width: WidthOpt = None, height: HeightOpt = None,
    fx: FocalXOpt = None, fy: FocalYOpt = None, cx: CentreXOpt = None, cy: CentreYOpt = None,
    depth_noise: NoiseOpt = None, min_distance: MinDistanceOpt = None, max_distance: MaxDistanceOpt = None,
    zenoh_mode: ZenohModeOpt = None, zenoh_connect: ZenohConnectOpt = None,
    zenoh_listen: ZenohListenOpt = None,
) -> None:
    """Stream rendered RGB-D frames with exact labels on fsnet/frames/<source> over zenoh."""
    from fsnet.services.render.service import run_render
    from fsnet.services.render.settings import RenderSettings
    from fsnet.shared.pipeline.signals import stop_event_on_signals

    settings = settings_or_exit(
        RenderSettings, source=source, worker=worker, fps=fps, frames=frames, views_per_scene=views_per_scene,
        **_scene_flags(seed, split, categories, meshes, mesh_units, min_objects, max_objects, max_distractors,
                       width, height, fx, fy, cx, cy, depth_noise, min_distance, max_distance),
        **zenoh_overrides(zenoh_mode, zenoh_connect, zenoh_listen))
    try:
        report = run_render(settings, stop_event_on_signals())
    except (ValueError, RuntimeError) as e:
        raise fail(str(e)) from None
    typer.echo(f"published {report.frames} frames at {report.frames_per_s:.1f} frames/s")


def dataset(
    out: Annotated[Path, typer.Option(help="dataset folder (a second run resumes it)")],
    scenes: Annotated[int | None, typer.Option(help="scenes in the split [default: 10]")] = None,
    frames_per_scene: Annotated[int | None, typer.Option(help="views per scene [default: 10]")] = None,
    contact_sheet: Annotated[bool | None, typer.Option(
        "--contact-sheet/--no-contact-sheet", help="write contact_sheet_<split>.png [default: no]")] = None,
    seed: SeedOpt = None, split: SplitOpt = None, categories: CategoriesOpt = None, meshes: MeshesOpt = None,
    mesh_units: MeshUnitsOpt = None, min_objects: MinObjectsOpt = None, max_objects: MaxObjectsOpt = None,
    max_distractors: DistractorsOpt = None, width: WidthOpt = None, height: HeightOpt = None,
    fx: FocalXOpt = None, fy: FocalYOpt = None, cx: CentreXOpt = None, cy: CentreYOpt = None,
    depth_noise: NoiseOpt = None, min_distance: MinDistanceOpt = None, max_distance: MaxDistanceOpt = None,
) -> None:
    """Write (or resume) a BOP-format dataset of rendered frames, with fsnet sidecars."""
    from tqdm import tqdm

    from fsnet.services.render.service import run_dataset
    from fsnet.services.render.settings import DatasetSettings

    settings = settings_or_exit(
        DatasetSettings, out=out, scenes=scenes, frames_per_scene=frames_per_scene,
        contact_sheet=contact_sheet,
        **_scene_flags(seed, split, categories, meshes, mesh_units, min_objects, max_objects, max_distractors,
                       width, height, fx, fy, cx, cy, depth_noise, min_distance, max_distance))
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
