"""The estimator: decoded frame -> per-object points -> one micro-batched forward pass -> poses.

Per request, :meth:`Estimator.prepare` runs the 2D detector when the request brought no detections,
then crops every detection (the injected :data:`CropFn`, the
same per-object preprocessing training uses) on the caller's thread; the objects that have
points go to the inference worker as one job; :meth:`Estimator.finish` assembles the
:class:`PoseEstimate` in the order of the detections, encodes it once, and publishes exactly
those bytes (the HTTP body and the zenoh payload are the same bytes). A detection that cannot be
estimated gets an entry with ``error`` set and never fails the frame.
"""

from __future__ import annotations

import asyncio
import dataclasses
import time
from collections.abc import Callable
from concurrent.futures import Future
from concurrent.futures import TimeoutError as FutureTimeout
from dataclasses import dataclass, field

import numpy as np

from fsnet.shared.geometry.boxes import bbox_pixel_slices
from fsnet.shared.inference.batcher import BatchOutput, MicroBatcher
from fsnet.shared.inference.detector_slot import DetectorSlot
from fsnet.shared.inference.errors import DeadlineExceeded, InvalidInput, NotReady
from fsnet.shared.inference.inputs import DecodedFrame, ObjectQuery
from fsnet.shared.inference.metrics import InferenceMetrics
from fsnet.shared.inference.model import ModelInfo
from fsnet.shared.inference.registry import ModelRegistry
from fsnet.shared.messages import (
    ObjectPose,
    PoseEstimate,
    TimingMs,
    encode_pose_estimate,
    failed_object_pose,
    object_pose,
)

#: (depth_m (H, W) float32, K (3, 3), bbox_xyxy, category, model, rng) -> (model.n_points, 3) float32
#: camera-frame points of the object, or a short reason why there are none (e.g. too few valid depth
#: pixels). ``model`` carries the point count and the crop parameters the model was trained with.
CropFn = Callable[[np.ndarray, np.ndarray, tuple[float, float, float, float], str, ModelInfo, np.random.Generator],
                  "np.ndarray | str"]

_NO_DEPTH = np.zeros((0, 0), np.float32)

#: Receives every estimate with its encoded JSON (the zenoh pose publisher).
EstimateSink = Callable[[PoseEstimate, bytes], None]


@dataclass
class Prepared:
    frame: DecodedFrame
    started: float  # time.monotonic() when the request arrived
    deadline: float
    model_version: str
    points: np.ndarray  # (K, N, 3) of the objects that have points
    category: np.ndarray  # (K,)
    rows: list[int]  # index in frame.objects of each of the K objects
    errors: dict[int, str] = field(default_factory=dict)
    preprocess_ms: float = 0.0
    detect_ms: float = 0.0


def object_rng(seed: int, bbox_xyxy: tuple[float, float, float, float], category: str) -> np.random.Generator:
    """The generator that samples one object's points: seeded from the service's seed and the object itself
    (its box and category), so an object gets the same points alone or among others, in any order."""
    box_bits = np.asarray(bbox_xyxy, dtype="<f8").view("<u8").tolist()
    return np.random.default_rng([seed, *box_bits, *category.encode()])


def _box_problem(bbox: tuple[float, float, float, float], height: int, width: int) -> str | None:
    x1, y1, x2, y2 = bbox
    if x2 <= x1 or y2 <= y1:
        return "empty box (needs x2 > x1 and y2 > y1)"
    if bbox_pixel_slices(bbox, height, width) is None:
        return "box lies outside the image"
    return None


class Estimator:
    """Args:
        detectors: the server's detector, for frames without detections; None: such frames are refused (422).
        max_objects: the most objects the detector may add to one frame (the server's object limit).
    """

    def __init__(self, registry: ModelRegistry, batcher: MicroBatcher, crop: CropFn, metrics: InferenceMetrics,
                 deadline_s: float, publish: EstimateSink | None = None, seed: int = 0,
                 detectors: DetectorSlot | None = None, max_objects: int | None = None):
        self._registry = registry
        self._batcher = batcher
        self._crop = crop
        self._metrics = metrics
        self.deadline_s = deadline_s
        self._publish = publish
        self._seed = seed
        self._detectors = detectors
        self._max_objects = max_objects

    def detect(self, frame: DecodedFrame) -> DecodedFrame:
        """``frame`` with the detector's objects when it asks for them (``frame.detect``), else as it is."""
        query = frame.detect
        if query is None:
            return frame
        if self._detectors is None:
            raise InvalidInput("this server runs no 2D detector (--detector none): give detections")
        detector = self._detectors.current
        if detector is None:
            raise InvalidInput("no detector is loaded (GET /v2/models/detector says why): train one with fsnet "
                               "train-detector and start fsnet serve with --detector <its run folder>, place one in "
                               "models/default-detector, or give detections")
        reads = detector.config.input
        if reads != "depth" and frame.rgb is None:
            raise InvalidInput(f"this server's detector reads colour ({reads} input): send rgb with the request, "
                               "or give detections")
        limit = min(query.max_objects, self._max_objects or query.max_objects)
        found = detector.detect(frame.rgb, frame.depth_m, fx_px=frame.intrinsics.fx, min_score=query.min_score,
                                 max_objects=limit)
        objects = [ObjectQuery(d.category, d.score, d.bbox_xyxy) for d in found]
        return dataclasses.replace(frame, objects=objects, detect=None)

    def prepare(self, frame: DecodedFrame, started: float) -> Prepared:
        """Detect (frames without detections), crop and sample every object; raises :class:`NotReady`
        when no model is loaded."""
        model = self._registry.current
        if model is None:
            raise NotReady("no model is loaded yet; see GET /v2/health/ready and GET /v2/models/fsnet")
        t_detect = time.monotonic()
        frame = self.detect(frame)
        t0 = time.monotonic()
        n, info = model.info.n_points, model.info
        K = frame.intrinsics.matrix()
        height, width = frame.depth_m.shape
        points, category, rows, errors = [], [], [], {}
        for i, obj in enumerate(frame.objects):
            problem = obj.error or _box_problem(obj.bbox_xyxy, height, width)
            if problem is None and obj.category not in info.categories:
                problem = f"model {info.version} was not trained on category {obj.category!r}"
            if problem is None:
                try:
                    # A mask leaves the crop only the object's own pixels: the others read as no measurement.
                    depth_m = frame.depth_m if obj.mask is None else np.where(obj.mask, frame.depth_m, 0.0)
                    result = self._crop(depth_m.astype(np.float32, copy=False), K, obj.bbox_xyxy, obj.category, info,
                                        object_rng(self._seed, obj.bbox_xyxy, obj.category))
                except ValueError as e:  # the crop refusing its input is this object's problem, not the frame's
                    result = f"cannot crop this box: {e}"
                if isinstance(result, str):
                    problem = result
                elif not np.isfinite(result).all():  # caught here, it is this object's error, not its batch's
                    problem = "the crop gave non-finite points (check the intrinsics and the depth scale)"
                else:
                    points.append(result)
                    category.append(info.categories.index(obj.category))
                    rows.append(i)
            if problem is not None:
                errors[i] = problem
        stacked = np.stack(points).astype(np.float32, copy=False) if points else np.zeros((0, n, 3), np.float32)
        # The depth image is not needed past the crop: a request waiting for the network holds only its
        # points (a 4096 x 4096 depth is 64 MB, and hundreds of requests can wait).
        return Prepared(dataclasses.replace(frame, depth_m=_NO_DEPTH, rgb=None), started, started + self.deadline_s,
                        info.version, stacked, np.asarray(category, dtype=np.int64), rows, errors,
                        1e3 * (time.monotonic() - t0), 1e3 * (t0 - t_detect))

    def _prepare_announced(self, frame: DecodedFrame, started: float) -> Prepared:
        """:meth:`prepare` with the worker told that a job is coming (it may wait for it to batch)."""
        self._batcher.announce()
        try:
            return self.prepare(frame, started)
        except BaseException:
            self._batcher.withdraw()
            raise

    def _submit_announced(self, prepared: Prepared) -> Future[BatchOutput] | None:
        """Queue the prepared objects (None when no object has points: nothing to run)."""
        if not prepared.rows:
            self._batcher.withdraw()
            return None
        return self._batcher.submit(prepared.points, prepared.category, prepared.deadline, announced=True)

    def finish(self, prepared: Prepared, output: BatchOutput | None) -> tuple[PoseEstimate, bytes]:
        """Assemble, encode and publish the estimate; returns it with its JSON bytes."""
        frame = prepared.frame
        objects: list[ObjectPose] = []
        by_row = {row: k for k, row in enumerate(prepared.rows)}
        for i, obj in enumerate(frame.objects):
            error = prepared.errors.get(i)
            if error is None and output is not None:
                k = by_row[i]
                R, t, size = (output.prediction.rotation[k], output.prediction.translation_m[k],
                              output.prediction.size_m[k])
                if all(np.all(np.isfinite(a)) for a in (R, t, size)) and np.all(size >= 0):
                    objects.append(object_pose(obj.category, obj.score, list(obj.bbox_xyxy), R, t, size,
                                               obj.instance_id))
                    continue
                error = "the model produced a non-finite pose or a negative size"
            elif error is None:  # no network output (nothing was run): an object without a pose is a failed one
                error = "the pose network did not run"
            objects.append(failed_object_pose(obj.category, obj.score, list(obj.bbox_xyxy), error, obj.instance_id))
        ok = sum(o.error is None for o in objects)
        self._metrics.objects.labels(result="ok").inc(ok)
        self._metrics.objects.labels(result="error").inc(len(objects) - ok)
        # decode covers everything before the network: image decoding and the crop of every object.
        timing = TimingMs(decode=frame.decode_ms + prepared.preprocess_ms, detect=prepared.detect_ms,
                          model=output.model_ms if output else 0.0, total=1e3 * (time.monotonic() - prepared.started))
        estimate = PoseEstimate(model_version=output.model.version if output else prepared.model_version,
                                camera_id=frame.camera_id, frame_id=frame.frame_id, stamp_ns=frame.stamp_ns,
                                source_seq=frame.source_seq, objects=objects, timing_ms=timing)
        payload = encode_pose_estimate(estimate)
        if self._publish is not None:
            self._publish(estimate, payload)
        return estimate, payload

    def estimate(self, frame: DecodedFrame, started: float | None = None) -> tuple[PoseEstimate, bytes]:
        """Blocking estimate (zenoh queries and streamed frames): prepare, wait for the worker, finish."""
        prepared = self._prepare_announced(frame, time.monotonic() if started is None else started)
        del frame  # its depth image goes as soon as the crop is done (see prepare)
        future = self._submit_announced(prepared)
        output = None
        if future is not None:
            try:
                output = future.result(timeout=max(prepared.deadline - time.monotonic(), 0.0))
            except FutureTimeout:
                future.cancel()
                raise DeadlineExceeded(f"no result within the {self.deadline_s:.3g} s deadline") from None
        return self.finish(prepared, output)

    async def estimate_async(self, frame: DecodedFrame, started: float) -> tuple[PoseEstimate, bytes]:
        """The same as :meth:`estimate` without blocking the event loop: CPU work runs on threads and
        the wait for the worker is an await."""
        prepared = await asyncio.to_thread(self._prepare_announced, frame, started)
        del frame  # its depth image goes as soon as the crop is done (see prepare)
        future = self._submit_announced(prepared)
        output = None
        if future is not None:
            try:
                output = await asyncio.wait_for(asyncio.wrap_future(future),
                                                timeout=max(prepared.deadline - time.monotonic(), 0.0))
            except TimeoutError:
                raise DeadlineExceeded(f"no result within the {self.deadline_s:.3g} s deadline") from None
        return await asyncio.to_thread(self.finish, prepared, output)
