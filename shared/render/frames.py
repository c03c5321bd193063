"""Frame assembly: scenes and views in, :class:`fsnet.shared.messages.Frame` messages out.

Frame ``seq`` of a worker shows view ``seq % views_per_scene`` of scene
``seq // views_per_scene``; both are drawn from the worker's :class:`FrameSeeds`, so a frame
depends only on (seed, worker index, settings, seq). With the same stamp it is the same bytes.

The frame's arrays (shared/messages/frame.py):

=========  =========  ========  ==============================================================
name       shape      dtype     meaning
=========  =========  ========  ==============================================================
rgb        (H, W, 3)  uint8     sRGB colour, pixel centres sampled (no antialiasing)
depth      (H, W)     float32   z-depth in metres after the sensor model (noise-free when the
                                model is off), 0 = no measurement
mask       (H, W)     uint8     visible instance id (uint16 when a scene has > 255 objects),
                                0 = table, distractor or background; exact, noise-free
=========  =========  ========  ==============================================================
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from fsnet.shared.messages import Frame, FrameMeta, Intrinsics, make_frame
from fsnet.shared.render.depth_noise import DepthNoiseConfig, apply_depth_noise
from fsnet.shared.render.intrinsics import check_render_intrinsics
from fsnet.shared.render.labels import annotate_objects
from fsnet.shared.render.renderer import Renderer, Silhouette
from fsnet.shared.render.sampler import SceneSampler
from fsnet.shared.render.scene import Scene, View
from fsnet.shared.render.seeds import FrameSeeds


@dataclass(frozen=True, eq=False)
class RenderedView:
    """One rendered frame and what the BOP writer needs beyond it.

    Attributes:
        frame: the frame message.
        scene_index, view_index: where it comes from in the worker's stream.
        silhouettes: per annotated object (order of ``frame.meta.objects``), its pixels
            rendered alone; None when visibility was not measured.
        T_world_from_cam: (4, 4) camera pose in the scene's world frame (OpenCV axes).
    """

    frame: Frame
    scene_index: int
    view_index: int
    silhouettes: list[Silhouette] | None
    T_world_from_cam: np.ndarray


_pool: ThreadPoolExecutor | None = None


def _sensor_thread() -> ThreadPoolExecutor:
    """The one thread that runs the sensor model beside rendering (the model releases the GIL)."""
    global _pool
    if _pool is None:
        _pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="sensor-model")
    return _pool


class FrameRenderer:
    """Renders the frames of one worker's stream.

    Args:
        sampler: draws scenes and views.
        intrinsics: the camera (validated by :func:`check_render_intrinsics`).
        seeds: the worker's random stream.
        backend: the renderer (shared/render/renderer.py), built by the caller for this camera.
        views_per_scene: consecutive frames showing one scene from different views (>= 1).
        noise: the depth sensor model, or None for noise-free depth.
        visibility: measure ``visible_fraction`` by rendering each object alone. Off is a
            throughput mode (see :func:`fsnet.shared.render.labels.annotate_objects`).
        handle_min_pixels: visible handle pixels for a mug's handle to count as visible.
        source_id: ``FrameMeta.source_id`` of every frame.
    """

    def __init__(self, sampler: SceneSampler, intrinsics: Intrinsics, seeds: FrameSeeds, *, backend: Renderer,
                 views_per_scene: int = 1, noise: DepthNoiseConfig | None = None, visibility: bool = True,
                 handle_min_pixels: int = 10, source_id: str = "render-0"):
        if views_per_scene < 1:
            raise ValueError(f"views_per_scene must be >= 1, got {views_per_scene}")
        self.sampler = sampler
        self.intrinsics = check_render_intrinsics(intrinsics)
        self.seeds = seeds
        self.views_per_scene = views_per_scene
        self.noise = noise
        self.visibility = visibility
        self.handle_min_pixels = handle_min_pixels
        self.source_id = source_id
        self.backend = backend
        self._scene_cache: tuple[int, Scene] | None = None

    def scene(self, scene_index: int) -> Scene:
        """Scene ``scene_index`` of the stream (the last one is kept: views of a scene come in a row)."""
        if self._scene_cache is None or self._scene_cache[0] != scene_index:
            self._scene_cache = (scene_index, self.sampler.sample_scene(self.seeds.scene_rng(scene_index)))
        return self._scene_cache[1]

    def render(self, scene_index: int, view_index: int, seq: int | None = None,
               stamp_ns: int | None = None) -> RenderedView:
        """Render view ``view_index`` of scene ``scene_index``.

        Args:
            seq: ``FrameMeta.seq``; default ``scene_index * views_per_scene + view_index``.
            stamp_ns: capture stamp; default the wall clock now.
        """
        scene = self.scene(scene_index)
        rng = self.seeds.view_rng(scene_index, view_index)
        view = self.sampler.sample_view(rng, scene, self.intrinsics)
        if seq is None:
            seq = scene_index * self.views_per_scene + view_index
        frame, silhouettes = self.render_view(scene, view, rng, seq=seq, stamp_ns=stamp_ns)
        return RenderedView(frame=frame, scene_index=scene_index, view_index=view_index,
                            silhouettes=silhouettes, T_world_from_cam=view.camera.T_world_from_cam)

    def render_view(self, scene: Scene, view: View, rng: np.random.Generator, *, seq: int,
                    stamp_ns: int | None = None) -> tuple[Frame, list[Silhouette] | None]:
        """Render any scene and view into a frame; ``rng`` drives the sensor noise."""
        noisy: list[Future[np.ndarray]] = []

        def start_noise(depth_m: np.ndarray) -> None:
            # The sensor model runs on other cores while the id and silhouette passes render.
            K = view.camera.intrinsics.matrix()
            noisy.append(_sensor_thread().submit(apply_depth_noise, depth_m, K, rng, self.noise))

        passes = self.backend.render(scene, view, silhouettes=self.visibility,
                                     on_depth=start_noise if self.noise is not None else None)
        objects = annotate_objects(scene.objects, view.camera, passes, self.handle_min_pixels)
        depth = noisy[0].result() if noisy else passes.depth_m
        meta = FrameMeta(source_id=self.source_id, seq=seq,
                         stamp_ns=time.time_ns() if stamp_ns is None else stamp_ns,
                         intrinsics=view.camera.intrinsics, objects=objects)
        return make_frame(meta, passes.rgb, depth, passes.instance_ids), passes.silhouettes

    def stream(self, first_seq: int = 0) -> Iterator[RenderedView]:
        """Frames ``first_seq, first_seq + 1, ...`` forever."""
        seq = first_seq
        while True:
            yield self.render(seq // self.views_per_scene, seq % self.views_per_scene, seq=seq)
            seq += 1


__all__ = ["FrameRenderer", "RenderedView"]
