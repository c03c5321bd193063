"""``fsnet bench detect``: the 2D detector's latency, ``/estimate`` without boxes, and training speed.

All three on frames rendered for the run (640 x 480, REAL275 camera, five objects, sensor noise):

- ``detect_ms_p50``: one frame through :class:`Detector.detect` with the torch threads ``fsnet serve``
  uses, at a request's default ``min_score`` (the serving configuration);
- ``estimate_nobox_ms_p50_5obj``: ``POST /estimate`` without detections (``max_objects`` 5,
  ``min_score`` 0: the detector's five best boxes), whole round trip from a client, against a real
  server started for the run, with the medians of the server's own ``timing_ms`` parts beside it
  (``estimate_nobox_server_{decode,detect,model,total}_ms_p50``: where the round trip goes);
- ``train_images_per_s``: steps of :class:`DetectorTrainer` with the default recipe, after warm-up.
"""

from __future__ import annotations

import base64
import json
import os
import tempfile
import time
from pathlib import Path

import httpx
import torch

from fsnet.shared.bop import read_bop_frames
from fsnet.shared.bop.dataset import write_dataset
from fsnet.shared.bop.writer import BopWriter
from fsnet.shared.categories import CATEGORIES
from fsnet.shared.detection.config import DetectorTrainConfig
from fsnet.shared.detection.detector import Detector
from fsnet.shared.detection.train import DetectorTrainer
from fsnet.shared.messages import REAL275_INTRINSICS, Frame
from fsnet.shared.messages.images import encode_color_png, encode_depth_png
from fsnet.shared.messages.pose import DEFAULT_MIN_SCORE
from fsnet.shared.render import DepthNoiseConfig, FrameRenderer, FrameSeeds, PyrenderBackend, SceneConfig, SceneSampler
from fsnet.shared.shapes import ShapeSource
from fsnet.tools.bench.report import machine_description, percentile_ms
from fsnet.tools.bench.serve import serving

_SCENES, _VIEWS = 4, 2


def render_frames(root: Path, seed: int = 0) -> list[Frame]:
    """Eight 640 x 480 frames of five objects each, written as a BOP dataset in ``root`` and read back."""
    intrinsics = REAL275_INTRINSICS
    backend = PyrenderBackend(intrinsics.width, intrinsics.height)
    try:
        shapes = ShapeSource(CATEGORIES, split="test", instances_per_category=8)
        sampler = SceneSampler(SceneConfig(objects=(5, 5)), CATEGORIES, shapes.pick)
        renderer = FrameRenderer(sampler, intrinsics, FrameSeeds(seed), views_per_scene=_VIEWS,
                                 noise=DepthNoiseConfig(), backend=backend)
        write_dataset(renderer, BopWriter(root, "test", {"seed": seed, "note": "fsnet bench detect"}, intrinsics),
                      scenes=_SCENES, frames_per_scene=_VIEWS)
    finally:
        backend.close()
    return list(read_bop_frames(root))


def _serving_threads() -> int:
    return max(1, (os.cpu_count() or 2) - 1)  # fsnet serve's default (services/infer/settings.py)


def _detect_latencies(detector: Detector, frames: list[Frame], repeats: int) -> list[float]:
    # At the request's default min_score, as a request without one is served: a two-stage detector
    # classifies only the boxes that can reach it.
    for frame in frames[:2]:
        detector.detect(frame.rgb, frame.depth_m, fx_px=frame.meta.intrinsics.fx, min_score=DEFAULT_MIN_SCORE)
    latencies = []
    for i in range(repeats):
        frame = frames[i % len(frames)]
        t0 = time.perf_counter()
        detector.detect(frame.rgb, frame.depth_m, fx_px=frame.meta.intrinsics.fx, min_score=DEFAULT_MIN_SCORE)
        latencies.append(time.perf_counter() - t0)
    return latencies


def _nobox_body(frame: Frame) -> bytes:
    # The detector's five best boxes whatever their scores: five objects posed, whoever trained it.
    body = {"camera_id": "bench", "intrinsics": frame.meta.intrinsics.model_dump(), "max_objects": 5, "min_score": 0.0,
            "depth": {"png_base64": base64.b64encode(encode_depth_png(frame.depth_m)).decode(), "scale_m": 0.001},
            "rgb": {"png_base64": base64.b64encode(encode_color_png(frame.rgb)).decode()}}
    return json.dumps(body).encode()


#: The parts of the server's own ``timing_ms`` whose medians the benchmark reports beside the round trip.
_SERVER_PARTS = ("decode", "detect", "model", "total")


def _estimate_latencies(url: str, frames: list[Frame], requests: int
                        ) -> tuple[list[float], float, dict[str, list[float]]]:
    """Round-trip seconds of each request, the mean objects found, and the server's timing_ms of each."""
    bodies = [_nobox_body(f) for f in frames]
    latencies, found = [], 0
    server: dict[str, list[float]] = {part: [] for part in _SERVER_PARTS}
    with httpx.Client(base_url=url, timeout=60) as client:
        for i in range(requests + len(bodies)):
            t0 = time.perf_counter()
            r = client.post("/estimate", content=bodies[i % len(bodies)], headers={"content-type": "application/json"})
            elapsed = time.perf_counter() - t0
            if r.status_code != 200:
                raise RuntimeError(f"POST /estimate without detections answered {r.status_code}: {r.text[:300]}")
            if i >= len(bodies):  # the first pass over the frames warms up
                latencies.append(elapsed)
                answer = r.json()
                found += len(answer["objects"])
                for part in _SERVER_PARTS:
                    server[part].append(answer["timing_ms"][part] / 1e3)
    return latencies, found / max(1, len(latencies)), server


def _train_rate(root: Path, run_dir: Path, steps: int) -> float:
    warm = 3
    trainer = DetectorTrainer(DetectorTrainConfig(steps=warm), [root], run_dir, show_progress=False)
    trainer.run()
    resumed = DetectorTrainer(DetectorTrainConfig(steps=warm + steps), [root], run_dir, resume=True,
                              show_progress=False)
    return resumed.run().images_per_s


def run_detect_bench(detector_dir: Path, server_command: list[str], requests: int = 40, train_steps: int = 10
                     ) -> dict[str, float | int | str]:
    with tempfile.TemporaryDirectory(prefix="fsnet-bench-detect-") as tmp:
        root = Path(tmp) / "frames"
        frames = render_frames(root)
        threads_before = torch.get_num_threads()
        torch.set_num_threads(_serving_threads())
        try:
            detect = _detect_latencies(Detector.load(detector_dir), frames, requests)
        finally:
            torch.set_num_threads(threads_before)
        with serving([*server_command, "--detector", str(detector_dir)]) as url:
            estimate, objects, server = _estimate_latencies(url, frames, requests)
        rate = _train_rate(root, Path(tmp) / "run", train_steps)
    return {"detect_ms_p50": percentile_ms(detect, 50), "detect_ms_p95": percentile_ms(detect, 95),
            "estimate_nobox_ms_p50_5obj": percentile_ms(estimate, 50),
            "estimate_nobox_ms_p95_5obj": percentile_ms(estimate, 95), "estimate_nobox_mean_objects": objects,
            **{f"estimate_nobox_server_{part}_ms_p50": percentile_ms(server[part], 50) for part in _SERVER_PARTS},
            "train_images_per_s": rate, "serving_threads": _serving_threads(), **machine_description()}
