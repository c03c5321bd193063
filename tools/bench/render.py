"""``fsnet bench render``: the service render path against a bare pyrender loop, on the same scenes.

Per frame, interleaved so that both see the same machine load:

- **service**: everything ``fsnet render`` does for a frame: scene sampling (on a scene's
  first view), view sampling, RGB + depth + segmentation passes, one object-alone pass per
  object (visibility), labels, the depth sensor model, and ``encode_frame``;
- **service, no visibility**: the same without the object-alone passes;
- **bare**: only ``render(scene)`` (RGB + depth) and ``render(scene, SEG)`` of pyrender on the
  already built scene: the floor any renderer of these scenes pays.

All three use the same pyrender renderer (single-sample framebuffer, shared/render/gl_renderer.py)
and the same GL context. A warm-up pass over every frame first uploads meshes, compiles shaders
and fills the procedural shape cache, so shape generation is not timed.
"""

from __future__ import annotations

import time

from pyrender.constants import RenderFlags

from fsnet.shared.categories import CATEGORIES
from fsnet.shared.messages import REAL275_INTRINSICS, encode_frame
from fsnet.shared.render import (
    DepthNoiseConfig,
    FrameRenderer,
    FrameSeeds,
    PyrenderBackend,
    SceneConfig,
    SceneSampler,
    scaled_intrinsics,
)
from fsnet.shared.shapes import ShapeSource
from fsnet.tools.bench.report import machine_description

#: Procedural instances per category in the benchmark's shape pool.
_INSTANCES = 8


def run_render_bench(frames: int = 60, views_per_scene: int = 4, width: int = 640, height: int = 480,
                     seed: int = 0) -> dict[str, float | int | str]:
    """Render ``frames`` frames three ways; returns the flat figures of ``--json``."""
    intrinsics = scaled_intrinsics(REAL275_INTRINSICS, width, height)
    shapes = ShapeSource(CATEGORIES, split="test", instances_per_category=_INSTANCES)
    sampler = SceneSampler(SceneConfig(objects=(3, 5)), CATEGORIES, shapes.pick)
    backend = PyrenderBackend(width, height)
    seeds = FrameSeeds(seed)

    def renderer(visibility: bool) -> FrameRenderer:
        return FrameRenderer(sampler, intrinsics, seeds, views_per_scene=views_per_scene,
                             noise=DepthNoiseConfig(), visibility=visibility, source_id="bench",
                             backend=backend)

    with_vis, without_vis = renderer(True), renderer(False)
    offscreen, pyrender_scene = backend.offscreen_renderer, backend.pyrender_scene

    def service(r: FrameRenderer, i: int) -> float:
        start = time.perf_counter()
        encode_frame(r.render(i // views_per_scene, i % views_per_scene, seq=i).frame)
        return time.perf_counter() - start

    def bare(i: int) -> float:
        scene_index, view_index = divmod(i, views_per_scene)
        scene = sampler.sample_scene(seeds.scene_rng(scene_index))  # untimed: a bare loop gets scenes built
        view = sampler.sample_view(seeds.view_rng(scene_index, view_index), scene, intrinsics)
        seg_node_map, _ = backend.setup(scene, view)
        start = time.perf_counter()
        offscreen.render(pyrender_scene)
        offscreen.render(pyrender_scene, flags=RenderFlags.SEG, seg_node_map=seg_node_map)
        return time.perf_counter() - start

    objects = 0
    for i in range(frames):  # warm-up
        objects += len(with_vis.render(i // views_per_scene, i % views_per_scene, seq=i).frame.meta.objects)
        bare(i)
    totals = {"service": 0.0, "bare": 0.0, "no_vis": 0.0}
    for i in range(frames):
        # Rotate the order so that no mode always runs right after another (caches, clocks).
        order = [("service", lambda i=i: service(with_vis, i)), ("bare", lambda i=i: bare(i)),
                 ("no_vis", lambda i=i: service(without_vis, i))]
        for name, run in order[i % 3:] + order[:i % 3]:
            totals[name] += run()
    backend.close()
    service_fps, bare_fps, no_vis_fps = (frames / totals[k] for k in ("service", "bare", "no_vis"))
    return {
        "service_fps": service_fps, "bare_fps": bare_fps, "ratio": service_fps / bare_fps,
        "service_fps_no_visibility": no_vis_fps, "ratio_no_visibility": no_vis_fps / bare_fps,
        "frames": frames, "width": width, "height": height, "views_per_scene": views_per_scene,
        "objects_per_frame": objects / frames, **machine_description(),
    }


__all__ = ["run_render_bench"]
