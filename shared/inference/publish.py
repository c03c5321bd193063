"""Publishing every estimate on ``fsnet/poses/<camera_id>`` (POSES_QOS: drop, never stall the estimator)."""

from __future__ import annotations

import threading
from collections import OrderedDict

import zenoh

from fsnet.shared.inference.metrics import InferenceMetrics
from fsnet.shared.messages import PoseEstimate
from fsnet.shared.messages.keys import poses_key
from fsnet.shared.transport import POSES_QOS, declare_publisher

_MAX_PUBLISHERS = 256  # camera ids come from clients: keep the declared publishers bounded


class PosePublisher:
    def __init__(self, session: zenoh.Session, metrics: InferenceMetrics):
        self._session = session
        self._metrics = metrics
        self._publishers: OrderedDict[str, zenoh.Publisher] = OrderedDict()
        self._lock = threading.Lock()

    def publish(self, estimate: PoseEstimate, payload: bytes) -> None:
        """Put ``payload`` (the encoded ``estimate``) on its camera's key."""
        key = poses_key(estimate.camera_id)
        with self._lock:
            publisher = self._publishers.get(key)
            if publisher is None:
                publisher = declare_publisher(self._session, key, POSES_QOS, encoding=zenoh.Encoding.APPLICATION_JSON)
                self._publishers[key] = publisher
                if len(self._publishers) > _MAX_PUBLISHERS:
                    self._publishers.popitem(last=False)[1].undeclare()
            else:
                self._publishers.move_to_end(key)
            publisher.put(payload)
        self._metrics.published.inc()

    def close(self) -> None:
        with self._lock:
            for publisher in self._publishers.values():
                publisher.undeclare()
            self._publishers.clear()
