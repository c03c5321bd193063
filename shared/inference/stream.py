"""Streaming inference: estimate poses for every frame on ``fsnet/frames/**`` and publish them.

The zenoh callback decodes the frame (zero-copy views) and appends it to a small ring; when
frames arrive faster than they can be estimated the oldest waiting frame is evicted and counted,
so the callback never blocks zenoh's receive thread (frames travel with BLOCK congestion
control, docs/messages.md) and memory never grows. One thread takes frames in arrival order and
estimates them through the shared micro-batching worker; the detections are the frame's
annotated 2D boxes (``detect=None``), or the server's detector's (``detect`` set, and for every frame
without annotations, as a camera's), and each estimate carries the frame's ``seq`` and ``stamp_ns``.
"""

from __future__ import annotations

import logging
import threading
from collections import deque
from dataclasses import dataclass

import zenoh

from fsnet.shared.inference.errors import InferenceError, Overloaded
from fsnet.shared.inference.estimator import Estimator
from fsnet.shared.inference.inputs import DetectorQuery, decode_frame_objects
from fsnet.shared.inference.metrics import InferenceMetrics
from fsnet.shared.messages import Frame, decode_frame
from fsnet.shared.transport import DecodingSubscriber

log = logging.getLogger(__name__)


@dataclass
class StreamCounts:
    received: int = 0
    estimated: int = 0
    dropped: int = 0  # evicted unseen because newer frames arrived
    busy: int = 0  # refused by a full inference queue
    refused: int = 0  # more objects than the server takes (FSNET_MAX_OBJECTS), refused unseen
    failed: int = 0


class FrameStream:
    def __init__(self, session: zenoh.Session, key: str, estimator: Estimator, metrics: InferenceMetrics,
                 capacity: int = 2, max_objects: int | None = None, detect: DetectorQuery | None = None):
        self.key = key
        self._detect = detect
        self._max_objects = max_objects
        self.counts = StreamCounts()
        self._estimator = estimator
        self._metrics = metrics
        self._ring: deque[Frame] = deque()
        self._capacity = capacity
        self._cond = threading.Condition()
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="fsnet-frame-stream", daemon=True)
        self._thread.start()
        self.subscriber = DecodingSubscriber(session, key, decode_frame, self._on_frame)

    def _on_frame(self, frame: Frame, _sample: zenoh.Sample) -> None:
        with self._cond:
            self.counts.received += 1
            if self._max_objects is not None and len(frame.meta.objects) > self._max_objects:
                self.counts.refused += 1
                self._metrics.stream_frames.labels(outcome="refused").inc()
                if self.counts.refused == 1 or self.counts.refused % 1000 == 0:  # a flood must not flood the log
                    log.warning("refused frame %s/%d: %d objects, the limit is %d (%d refused so far)",
                                frame.meta.source_id, frame.meta.seq, len(frame.meta.objects), self._max_objects,
                                self.counts.refused)
                return
            if len(self._ring) >= self._capacity:
                self._ring.popleft()
                self.counts.dropped += 1
                self._metrics.stream_frames.labels(outcome="dropped").inc()
            self._ring.append(frame)
            self._cond.notify()

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._ring and not self._closed:
                    self._cond.wait()
                if self._closed:
                    return
                frame = self._ring.popleft()
            self._estimate(frame)

    def _estimate(self, frame: Frame) -> None:
        outcome = "estimated"
        try:
            self._estimator.estimate(decode_frame_objects(frame, self._detect))
        except Overloaded:
            outcome = "busy"
        except InferenceError as e:
            outcome = "failed"
            log.warning("frame %s/%d not estimated: %s", frame.meta.source_id, frame.meta.seq, e.detail)
        except Exception:
            outcome = "failed"
            log.exception("frame %s/%d not estimated", frame.meta.source_id, frame.meta.seq)
        with self._cond:
            setattr(self.counts, outcome, getattr(self.counts, outcome) + 1)
        self._metrics.stream_frames.labels(outcome=outcome).inc()

    def close(self) -> None:
        self.subscriber.close()
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        self._thread.join(timeout=30)
